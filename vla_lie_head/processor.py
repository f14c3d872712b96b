"""The processor: a raw LIBERO observation -> the model's inputs, the model's output -> an env action.

Written once here and used by the data pipeline (training samples), the policy (inference), training's
validation (through the policy) and the evaluation harness, so that the same frame gives the same
pixels and the same proprio everywhere. Two halves, because in the harness they run in different
processes (the simulator's workers and the process that holds the model):

* the *environment side*, plain numpy: :func:`upright` (LIBERO renders upside down; the only place the
  flip is written), :func:`proprio_from_obs` (the layout of ``contract.PROPRIO_LAYOUT``),
  :func:`observation_to_model_input`, and :func:`env_actions` (the gripper convention, binarized);
* the *model side*, :class:`PolicyProcessor`: upright uint8 frames -> ``(N, 3, S, S)`` with the training
  augmentation or the evaluation center crop, and the proprio's ``BOUNDS_Q99`` normalization.
  A policy with another image pipeline (OpenVLA-OFT's released checkpoints) subclasses it.

Action unnormalization is the head's (its statistics are buffers saved with it, on the model's device):
every head speaks raw LIBERO units on both sides (``heads/base.py``), so the processor's output side
is only the gripper convention.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from vla_lie_head.contract import ACTION_DIM, DEFAULT_SHAPES, GRIPPER_CONVENTIONS, PROPRIO_ROTATIONS
from vla_lie_head.data.transforms import AugmentConfig, augment_images, center_crop_resize, flip_upright
from vla_lie_head.geometry.quaternion import quaternion_to_axis_angle, xyzw_to_wxyz
from vla_lie_head.normalization import DimensionStatistics, normalize_bounds_q99

CAMERA_KEYS = ("agentview_image", "robot0_eye_in_hand_image")  # the simulator's [third-person, wrist]


# ---------------------------------------------------------------------------------- environment side
def upright(frame: np.ndarray) -> np.ndarray:
    """A LIBERO camera frame ``(..., H, W, 3)`` turned by 180 degrees (``[::-1, ::-1]``), contiguous."""
    return flip_upright(np.asarray(frame), channels_last=True)


def eef_axis_angle(quat_xyzw: np.ndarray, rotation: str = "robosuite") -> np.ndarray:
    """robosuite (x, y, z, w) eef quaternion -> axis-angle (3,), float64.

    ``robosuite`` (default): robosuite's ``quat2axisangle`` convention (angle ``2 acos(w)`` in [0, 2 pi],
    no sign canonicalization), which is how LIBERO's ``ee_states`` and OFT's evaluation compute it:
    the Panda's home orientation has ``w`` near 0, so the canonical ("shortest") form would flip the
    vector's sign between nearby poses and disagree with the training data.
    """
    if rotation not in PROPRIO_ROTATIONS:
        raise ValueError(f"proprio_rotation {rotation!r}: expected one of {PROPRIO_ROTATIONS}")
    q = torch.as_tensor(np.asarray(quat_xyzw, dtype=np.float64))
    q = q / torch.linalg.vector_norm(q)
    return quaternion_to_axis_angle(xyzw_to_wxyz(q), shortest=(rotation == "shortest")).numpy()


def proprio_from_obs(obs: Mapping[str, np.ndarray], rotation: str = "robosuite") -> np.ndarray:
    """float32 (8,) = eef pos (3) + eef axis-angle (3) + gripper qpos (2), as the demos' ``ee_states ++
    gripper_states``."""
    proprio = np.concatenate([
        np.asarray(obs["robot0_eef_pos"], dtype=np.float64),
        eef_axis_angle(obs["robot0_eef_quat"], rotation),
        np.asarray(obs["robot0_gripper_qpos"], dtype=np.float64),
    ])
    return proprio.astype(np.float32)


def observation_to_model_input(obs: Mapping[str, np.ndarray], rotation: str = "robosuite") -> dict[str, np.ndarray]:
    """One LIBERO observation -> ``images`` uint8 (2, H, W, 3) upright [third-person, wrist] and ``proprio``."""
    images = np.stack([upright(obs[k]) for k in CAMERA_KEYS])
    return {"images": images.astype(np.uint8, copy=False), "proprio": proprio_from_obs(obs, rotation)}


def env_actions(chunk: np.ndarray, convention: str = "libero") -> np.ndarray:
    """A policy chunk (..., 7) -> actions for ``env.step``: gripper binarized to -1 (open) / +1 (close).

    ``libero``: the policy already outputs LIBERO's sign. ``oft``: OFT's released checkpoints output the
    gripper in [0, 1] with 1 = open (the RLDS convention): mapped to [-1, 1] and the sign inverted.
    Binarized with ``np.sign`` as OFT does (``normalize_gripper_action(binarize=True)``), so an output exactly
    on the threshold (0; 0.5 under ``oft``) is sent as 0, not as -1.
    """
    if convention not in GRIPPER_CONVENTIONS:
        raise ValueError(f"gripper_convention {convention!r}: expected one of {GRIPPER_CONVENTIONS}")
    out = np.array(chunk, dtype=np.float64, copy=True)
    if out.shape[-1] != ACTION_DIM:
        raise ValueError(f"action chunk: expected last dimension {ACTION_DIM}, got shape {out.shape}")
    g = out[..., -1]
    if convention == "oft":
        g = -(2.0 * g - 1.0)  # [0, 1] with 1 = open -> [-1, 1] with +1 = close
    out[..., -1] = np.sign(g) + 0.0  # + 0.0 turns -0.0 into 0.0 (the same action; one digest for it)
    return out


# ---------------------------------------------------------------------------------- model side
@dataclass
class PolicyProcessor:
    """Upright frames -> model images, raw proprio -> normalized; one instance per policy or dataset.

    ``crop_area`` is the evaluation-time center crop (1.0: resize only); training's random crop uses
    ``augmentation.crop_area``, the same area, so both see objects at the same scale.
    """

    image_size: int = DEFAULT_SHAPES.image_size
    crop_area: float = 0.9
    augmentation: AugmentConfig | None = None  # the training split's (None: never augment)
    # the privileged-state condition: the objects whose poses follow the robot proprio (none: the VLA's input)
    objects: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not 0.0 < self.crop_area <= 1.0:
            raise ValueError(f"PolicyProcessor.crop_area must be in (0, 1], got {self.crop_area}")

    @property
    def gripper_convention(self) -> str:
        return "libero"

    def model_images(self, images: np.ndarray | torch.Tensor) -> torch.Tensor:
        """Upright uint8 ``(B, N, H, W, 3)`` -> model input ``(B, N, 3, S, S)``: the evaluation crop, resized."""
        x = torch.as_tensor(np.ascontiguousarray(images) if isinstance(images, np.ndarray) else images)
        if x.dtype != torch.uint8 or x.ndim != 5 or x.shape[-1] != 3:
            raise ValueError(f"images: expected uint8 (B, N, H, W, 3), got {x.dtype} {tuple(x.shape)}")
        b, n = x.shape[:2]
        x = x.permute(0, 1, 4, 2, 3).reshape(b * n, 3, x.shape[2], x.shape[3])
        x = center_crop_resize(x, self.image_size, crop_area=self.crop_area)
        return x.reshape(b, n, 3, self.image_size, self.image_size)

    def sample_images(self, frames: Sequence[torch.Tensor], generator: torch.Generator | None = None) -> torch.Tensor:
        """One sample's upright uint8 ``(3, H, W)`` frames -> ``(N, 3, S, S)``.

        With ``augmentation`` (training) each frame gets its own random crop and jitter from ``generator``;
        otherwise the same center crop as :meth:`model_images`.
        """
        size = self.image_size
        if self.augmentation is not None:
            return torch.cat([augment_images(f[None], size, self.augmentation, generator) for f in frames])
        return torch.stack([center_crop_resize(f, size, self.crop_area) for f in frames])

    def state_proprio(self, proprio: np.ndarray, privileged: Sequence[Mapping] | None) -> np.ndarray:
        """The privileged-state condition's input: the robot proprio ``(B, 8)`` followed by each of
        :attr:`objects`' pose from the simulator's state (``libero_eval.privileged``), as the training data's
        rows (``data/object_state.py``)."""
        from vla_lie_head.data.object_state import poses_from_privileged

        proprio = np.asarray(proprio, dtype=np.float32)
        if privileged is None or len(privileged) != len(proprio):
            raise ValueError("batch['privileged']: this policy conditions on the objects' poses "
                             f"{list(self.objects)}; the batch carries no privileged simulator state for each sample "
                             "(the LIBERO harness attaches it to policies with needs_privileged_state)")
        poses = np.stack([poses_from_privileged(p["objects"], self.objects) for p in privileged])
        return np.concatenate([proprio, poses.astype(np.float32)], axis=1)

    def normalize_proprio(self, proprio: torch.Tensor, stats: DimensionStatistics) -> torch.Tensor:
        """Raw proprio ``(B, P)`` -> ``BOUNDS_Q99``-normalized float32 on the same device."""
        return normalize_bounds_q99(proprio.float(), stats)
