"""The policy contract: the shapes every part of the project agrees on, written once.

The backbone's number of action slots, the heads' chunk size, the data pipeline's chunk length and the
evaluation harness's open-loop steps are all the same few numbers. They live here, in a module that
imports nothing heavy (no torch), so that every part can derive its defaults from :data:`DEFAULT_SHAPES`
and check a loaded policy against its own :class:`PolicyShapes` with one error format
(:func:`check_equal`): the place, the field and both values.

A policy's own shapes come from its :class:`~vla_lie_head.policy.PolicyConfig` (``config.shapes``);
this module only fixes LIBERO's defaults and the layout of an action and a proprio vector.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

# One LIBERO OSC_POSE action: dx, dy, dz, drx, dry, drz, gripper (-1 open, +1 close).
ACTION_DIM = 7
# The proprio vector, in order: eef position, eef axis-angle (robosuite's quat2axisangle), gripper qpos.
PROPRIO_LAYOUT: tuple[tuple[str, int], ...] = (("eef_pos", 3), ("eef_axis_angle", 3), ("gripper_qpos", 2))
PROPRIO_DIM = sum(n for _, n in PROPRIO_LAYOUT)
# The privileged-state condition appends, per object, its position and two rotation-matrix columns
# (vla_lie_head.data.object_state): the input is PROPRIO_DIM + OBJECT_POSE_DIM x (number of objects).
OBJECT_POSE_DIM = 9
# Cameras in model order: third-person, then wrist.
CAMERA_NAMES = ("agentview", "wrist")
# How a chunk's gripper is read (libero: -1 open, +1 close; oft: [0, 1] with 1 = open) and how the proprio's
# rotation is formed (robosuite's quat2axisangle, or the shortest axis-angle); vla_lie_head.processor applies them.
GRIPPER_CONVENTIONS = ("libero", "oft")
PROPRIO_ROTATIONS = ("robosuite", "shortest")
# How the harness seeds a policy's sampler over an episode's chunks: "chunk", a fresh seed per chunk (every chunk
# an independent draw; the default and every record made before the option); "episode", one seed for every chunk,
# so a sampler that maps (observation, noise) continuously keeps choosing the same mode as the observation evolves.
# A deterministic policy (l1) gives the same episode under both.
NOISE_SEEDINGS = ("chunk", "episode")


class ShapeMismatch(ValueError):
    """Two parts disagree on a shape; the message names where, the field and both values."""


def check_equal(where: str, name: str, got: Any, expected: Any, source: str = "the contract") -> None:
    """Raise :class:`ShapeMismatch` unless ``got == expected`` (e.g. a head's chunk size vs the policy's).

    The message reads ``<where>: <name> is <got>, expected <expected> (<source>)``, ``source`` saying
    whose value the expected one is.
    """
    if got != expected:
        raise ShapeMismatch(f"{where}: {name} is {got!r}, expected {expected!r} ({source})")


@dataclass(frozen=True)
class PolicyShapes:
    """The shapes of one policy: what its inputs and its output chunk look like."""

    chunk_size: int = 8  # H: actions per chunk (OpenVLA-OFT's LIBERO chunk; executed open loop)
    action_dim: int = ACTION_DIM
    num_images: int = len(CAMERA_NAMES)
    image_size: int = 224  # model input side S (OpenVLA's ViT)
    proprio_dim: int = PROPRIO_DIM

    def __post_init__(self) -> None:
        for name in ("chunk_size", "action_dim", "num_images", "image_size", "proprio_dim"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"PolicyShapes.{name}: expected a positive int, got {value!r}")

    @property
    def num_slots(self) -> int:
        """Backbone action slots: one hidden state per action dimension per chunk step (OFT's parallel decoding)."""
        return self.chunk_size * self.action_dim

    @property
    def chunk_shape(self) -> tuple[int, int]:
        return (self.chunk_size, self.action_dim)

    def check(self, where: str, **values: Any) -> None:
        """Every given field (or ``num_slots``) must equal this contract's; the error names both values."""
        for name, got in values.items():
            check_equal(where, name, got, getattr(self, name), "the policy's shapes")


DEFAULT_SHAPES = PolicyShapes()
