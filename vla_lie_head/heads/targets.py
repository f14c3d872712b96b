"""What a score head's 7-D "action" means (its target), and the state statistics it standardizes with.

Targets (``ScoreHeadConfig.target``):

* ``delta`` (LIBERO): ``a`` is an OSC_POSE delta; state = ``geometry.action_to_state(a)``; the result
  is ``geometry.state_to_action(x)`` clipped to the action box [-1, 1];
* ``pose``: ``a`` is a pose, ``p = a[0:3]`` (units as given), ``R = exp(rot_scale a[3:6])``; state =
  ``geometry.pose_to_state(R, p)``; the result is ``(p, rotvec(R) / rot_scale)`` with ``|rotvec| <= pi``
  (so for rot_scale 0.5 a rotation dim can reach 2 pi) and no clipping.

State statistics (``StateStatistics``): per state coordinate mean and std of the training targets in
the geometry's state space; the head uses them for its input standardization, its preconditioning
(the Gaussian posterior mean of the noise) and its optional data prior. Choice of the default, when the
caller passes no ``state_stats``: for the twist geometries with the ``delta`` target the state is a
linear function of the action, so the action statistics map exactly (omega = rot_scale a[3:6], v = a[0:3];
this is the original formula, kept bit for bit); otherwise (flat rotation states, pose targets) the
statistics are those of 8192 draws from the per-dimension Gaussian N(mean, std) of the action statistics
(clipped to [min, max], fixed seed) pushed through the same conversion as the targets: a consistent,
deterministic estimate, but one that ignores the correlations of the rotation dims. Callers that hold
the training targets should pass ``state_statistics(geometry, actions, target)`` instead (exact).
Every std is floored at ``MIN_STATE_STD``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from vla_lie_head.geometry import ActionGeometry, so3_exp, so3_log
from vla_lie_head.normalization import DimensionStatistics

TARGETS = ("delta", "pose")
MIN_STATE_STD = 1e-2  # floor for the input standardization of (nearly) constant state dims
_MC_DRAWS = 8192


def target_to_state(geometry: ActionGeometry, actions: torch.Tensor, target: str) -> torch.Tensor:
    """Targets (..., 6 or 7) -> states (..., state_dim) under the reading ``target``."""
    if target == "delta":
        return geometry.action_to_state(actions)
    if target == "pose":
        R = so3_exp(geometry.rot_scale * actions[..., 3:6])
        return geometry.pose_to_state(R, actions[..., 0:3].contiguous(), validate=False)
    raise ValueError(f"target must be one of {TARGETS}, got {target!r}")


def state_to_target(geometry: ActionGeometry, x: torch.Tensor, target: str) -> torch.Tensor:
    """States (..., state_dim) -> the 6 pose dims of the target (delta: clipped to [-1, 1])."""
    if target == "delta":
        return geometry.state_to_action(x).clamp(-1.0, 1.0)
    if target == "pose":
        R, p = geometry.state_to_pose(x)
        return torch.cat([p, so3_log(R) / geometry.rot_scale], dim=-1)
    raise ValueError(f"target must be one of {TARGETS}, got {target!r}")


@dataclass(frozen=True)
class StateStatistics:
    """Mean and std (state_dim,) of the targets in state space (std floored at MIN_STATE_STD)."""

    mean: np.ndarray
    std: np.ndarray

    def __post_init__(self) -> None:
        mean, std = np.asarray(self.mean, np.float64), np.asarray(self.std, np.float64)
        if mean.ndim != 1 or mean.shape != std.shape or not np.isfinite(mean).all() or not (std > 0).all():
            raise ValueError(f"StateStatistics: mean and std must be finite (D,) arrays with std > 0, "
                             f"got shapes {mean.shape}, {std.shape}")
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "std", std)

    @property
    def dim(self) -> int:
        return int(self.mean.shape[0])

    @classmethod
    def from_states(cls, x: torch.Tensor | np.ndarray) -> "StateStatistics":
        x = np.asarray(torch.as_tensor(x).detach().double().reshape(-1, np.shape(x)[-1]))
        return cls(x.mean(0), np.maximum(x.std(0), MIN_STATE_STD))


def state_statistics(geometry: ActionGeometry, actions: torch.Tensor, target: str = "delta") -> StateStatistics:
    """Exact state statistics of training targets ``actions`` (..., 7) (e.g. the whole training set)."""
    return StateStatistics.from_states(target_to_state(geometry, torch.as_tensor(actions).double(), target))


def default_target_states(geometry: ActionGeometry, stats: DimensionStatistics, target: str) -> torch.Tensor:
    """States (8192, state_dim) float64 of per-dimension Gaussian draws of the action statistics (clipped to
    [min, max], fixed seed): the stand-in for the training targets when a head is given none."""
    mean = np.asarray(stats.mean, dtype=np.float64)[:6]
    std = np.asarray(stats.std, dtype=np.float64)[:6]
    rng = np.random.default_rng(0)
    draws = np.clip(rng.normal(mean, std, size=(_MC_DRAWS, 6)),
                    np.asarray(stats.min, np.float64)[:6], np.asarray(stats.max, np.float64)[:6])
    return target_to_state(geometry, torch.from_numpy(draws), target)


def default_state_statistics(geometry: ActionGeometry, stats: DimensionStatistics, target: str) -> StateStatistics:
    """The head's statistics when none are given (see the module docstring for the choice)."""
    mean = np.asarray(stats.mean, dtype=np.float64)[:6]
    std = np.asarray(stats.std, dtype=np.float64)[:6]
    if target == "delta" and geometry.state_dim == 6:
        r = geometry.rot_scale
        return StateStatistics(np.concatenate([r * mean[3:6], mean[0:3]]),
                               np.maximum(np.concatenate([r * std[3:6], std[0:3]]), MIN_STATE_STD))
    return StateStatistics.from_states(default_target_states(geometry, stats, target))


def denoiser_embedding(geometry: ActionGeometry, x: torch.Tensor, target: str | None, pose: bool = False
                       ) -> torch.Tensor:
    """The continuous embedding a denoiser sees: ``geometry.embed(x)`` (``target`` None), or for a group geometry
    ``[vec R(x), executed_translation(x)]``: the rotation and the position the controller executes.

    Why the second: for a ``delta`` target the controller executes ``(exp(omega), a[0:3])`` (OSC_POSE is
    SO(3) x R^3), and ``lie``'s stored ``v`` is that commanded ``a[0:3]``; the translation of ``exp_SE3(omega, v)``,
    ``J_l(omega) v``, is a pose no controller executes, and the denoiser would have to undo the coupling to compare
    it with anything. For ``pose`` targets and for ``so3xr3`` the two embeddings coincide; a flat geometry's
    embedding is its own state either way.

    ``pose`` (``denoiser_input: pose_embedding``): ``[vec R, executed translation]`` of the valid pose nearest ``x``
    for every geometry (``state_to_pose``: the SVD / Gram-Schmidt projection of a flat rotation state), so a flat
    state's off-manifold entries do not reach the network; for the group geometries the same as above."""
    if pose:
        if target is None:
            raise ValueError("denoiser_embedding: the pose embedding needs the target (delta or pose)")
        return torch.cat([geometry.state_to_pose(x)[0].flatten(-2), executed_translation(geometry, x, target)], dim=-1)
    if target is None or not geometry.is_lie_group:
        return geometry.embed(x)
    return torch.cat([geometry.raw_rotation(x).flatten(-2), executed_translation(geometry, x, target)], dim=-1)


def embedding_statistics(geometry: ActionGeometry, states: torch.Tensor, target: str | None = None,
                         pose: bool = False) -> StateStatistics:
    """Mean and std (12,) of :func:`denoiser_embedding` of clean target states."""
    return StateStatistics.from_states(denoiser_embedding(geometry, torch.as_tensor(states).double(), target, pose))


def executed_translation(geometry: ActionGeometry, x: torch.Tensor, target: str) -> torch.Tensor:
    """The position the controller executes for state ``x`` (..., 3): the pose's position for a ``pose``
    target (for ``lie`` the translation of ``exp(x)``, not its coordinate ``J_l^-1 p``), the commanded delta
    ``a[0:3]`` for a ``delta`` target (the stored translation coordinates of every geometry)."""
    if target == "pose":
        return geometry.pose_translation(x)
    if target == "delta":
        return x[..., geometry.translation]
    raise ValueError(f"target must be one of {TARGETS}, got {target!r}")
