"""The paper's geometric analyses as plain functions on chunks and twists.

Every function takes raw LIBERO action chunks ``(..., H, 7)`` or twists ``(..., 6)`` (``(omega, v)``,
docs/conventions.md section 1-2) and returns numbers a table can hold. They are geometry-aware but head-agnostic, so
all three heads are measured by exactly the same code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from vla_lie_head.analysis.errors import rotation_error, translation_error
from vla_lie_head.geometry import (
    SE3Geometry,
    rotation_angle,
    se3_adjoint,
    se3_compose,
    se3_exp,
    se3_inverse,
    se3_log,
    so3_exp,
)


def _twists(actions: torch.Tensor, rot_scale: float) -> torch.Tensor:
    return SE3Geometry(rot_scale=rot_scale).action_to_twist(actions)


def chunk_action_error(
    pred: torch.Tensor, target: torch.Tensor, rot_scale: float = 0.5, translation_scale_m: float = 0.05
) -> dict[str, list[float]]:
    """Per chunk step: geodesic rotation error (degrees), translation error, gripper agreement.

    ``pred``/``target``: raw chunks ``(N, H, 7)``. Rotation and translation error are the project's one
    definition (:mod:`vla_lie_head.analysis.errors`); the translation error is given in controller units
    and in metres (x ``translation_scale_m``).
    """
    if pred.shape != target.shape or pred.shape[-1] != 7:
        raise ValueError(f"chunk_action_error: expected two (N, H, 7) chunks, got {tuple(pred.shape)} and {tuple(target.shape)}")
    pred, target = pred.double(), target.double()
    ang = torch.rad2deg(rotation_error(pred, target, rot_scale))  # (N, H)
    trans = translation_error(pred, target)
    grip = ((pred[..., 6] > 0) == (target[..., 6] > 0)).double()
    return {
        "rotation_error_deg": ang.mean(0).tolist(),
        "translation_error": trans.mean(0).tolist(),
        "translation_error_m": (trans * translation_scale_m).mean(0).tolist(),
        "gripper_accuracy": grip.mean(0).tolist(),
        "rotation_error_deg_mean": float(ang.mean()),
        "translation_error_mean": float(trans.mean()),
        "gripper_accuracy_mean": float(grip.mean()),
    }


def chunk_net_motion(actions: torch.Tensor, rot_scale: float = 0.5) -> torch.Tensor:
    """Compose a chunk's per-step motions ``exp(xi_1) ... exp(xi_H)`` -> ``(..., 4, 4)``.

    Used to compare where a chunk *goes* (its net displacement) rather than its per-step values.
    """
    g = se3_exp(_twists(actions.double(), rot_scale))  # (..., H, 4, 4)
    out = g[..., 0, :, :]
    for k in range(1, g.shape[-3]):
        out = se3_compose(out, g[..., k, :, :])
    return out


def _pose_distance(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Rotation angle (rad) + translation norm between poses: one scalar to rank samples by."""
    rel = se3_compose(se3_inverse(a), b)
    return rotation_angle(rel[..., :3, :3]) + (a[..., :3, 3] - b[..., :3, 3]).norm(dim=-1)


@dataclass
class ModeCoverage:
    near_first: float
    near_second: float
    near_neither: float
    near_both_fraction_of_scenes: float  # scenes in which samples reached both modes


def mode_coverage(
    samples: torch.Tensor, mode_chunks: torch.Tensor, rot_scale: float = 0.5, threshold: float = 0.5
) -> ModeCoverage:
    """Fraction of sampled chunks near each of two valid modes, and near neither.

    ``samples``: ``(S, M, H, 7)`` — M sampled chunks for each of S bimodal scenes.
    ``mode_chunks``: ``(S, 2, H, 7)`` — the expert chunk towards each of the two valid targets.
    A sample is *near* a mode when the distance between the net motions (translation norm in controller
    units plus rotation angle in radians) is below ``threshold`` times the distance between the two modes;
    with ``threshold = 0.5`` a sample can be near at most one mode. A regression head that averages the two
    modes lands half-way, i.e. near neither.
    """
    if samples.ndim != 4 or mode_chunks.ndim != 4 or mode_chunks.shape[1] != 2:
        raise ValueError(f"mode_coverage: samples (S, M, H, 7) and modes (S, 2, H, 7) expected, got "
                         f"{tuple(samples.shape)} and {tuple(mode_chunks.shape)}")
    g_s = chunk_net_motion(samples, rot_scale)  # (S, M, 4, 4)
    g_m = chunk_net_motion(mode_chunks, rot_scale)  # (S, 2, 4, 4)
    sep = _pose_distance(g_m[:, 0], g_m[:, 1]).clamp_min(1e-9)[:, None]  # (S, 1)
    d0 = _pose_distance(g_s, g_m[:, :1].expand_as(g_s)) / sep
    d1 = _pose_distance(g_s, g_m[:, 1:].expand_as(g_s)) / sep
    n0, n1 = d0 < threshold, d1 < threshold
    neither = ~(n0 | n1)
    both = (n0.any(1) & n1.any(1)).double().mean()
    return ModeCoverage(float(n0.double().mean()), float(n1.double().mean()), float(neither.double().mean()), float(both))


def manifold_validity(actions_or_twists: torch.Tensor, rot_scale: float = 0.5, is_twist: bool = False) -> dict[str, float]:
    """``||R^T R - I||_F`` and ``|det R - 1|`` of the rotations, computed in float32 as a GPU would.

    Every head here outputs axis-angle rotations mapped through ``exp``: these are float-precision small
    by construction, and this function measures that rather than assuming it.
    """
    x = actions_or_twists.float()
    omega = x[..., :3] if is_twist else rot_scale * x[..., 3:6]
    r = so3_exp(omega)
    eye = torch.eye(3, dtype=r.dtype)
    orth = (r.transpose(-1, -2) @ r - eye).flatten(-2).norm(dim=-1)
    det = (torch.linalg.det(r) - 1).abs()
    return {
        "orthogonality_error_median": float(orth.median()),
        "orthogonality_error_max": float(orth.max()),
        "determinant_error_median": float(det.median()),
        "determinant_error_max": float(det.max()),
    }


def lookahead_jitter(trajectory: list[torch.Tensor]) -> list[float]:
    """The paper's geodesic jitter: mean angle (degrees) between consecutive clean estimates.

    ``trajectory``: the sampler's clean estimates, K tensors of twists ``(B, H, 6)``; returns K - 1 values.
    """
    out = []
    for a, b in zip(trajectory[:-1], trajectory[1:]):
        ra, rb = so3_exp(a[..., :3].double()), so3_exp(b[..., :3].double())
        out.append(float(torch.rad2deg(rotation_angle(ra.transpose(-1, -2) @ rb)).mean()))
    return out


def frame_covariance(geometry, xi0: torch.Tensor, z: torch.Tensor, sigma: float, h: torch.Tensor) -> dict[str, float]:
    """How far ``perturb`` is from commuting with a change of world frame ``h``.

    For right (body-frame) noising on SE(3):
    ``h exp(perturb(xi0, z, s)) = exp(perturb(log(h exp(xi0)), z, s))`` exactly — the noise, expressed in the
    body frame, needs no change; expressed in the world frame it is mapped by ``Ad``:
    ``h g0 exp(s z) = exp(s Ad_{h g0} z) h g0``. Flat noising of the twist coordinates breaks the identity;
    this returns the geodesic discrepancy (rotation angle + translation norm) of both sides.
    Conjugation ``xi -> Ad_h xi`` (re-expressing a *relative* motion) commutes with both geometries,
    since ``Ad_h`` is linear; it is reported too so that nobody reads more into the first number.
    """
    xi0, z = xi0.double(), z.double()
    h = h.double().expand(*xi0.shape[:-1], 4, 4)
    lhs = se3_compose(h, se3_exp(geometry.perturb(xi0, z, sigma)))
    moved = se3_log(se3_compose(h, se3_exp(xi0)))
    rhs = se3_exp(geometry.perturb(moved, z, sigma))
    left = _pose_distance(lhs, rhs)
    # world-frame form of the same identity for the Lie geometry: the noise mapped by Ad_{h g0}
    hg0 = se3_compose(h, se3_exp(xi0))
    world = se3_compose(se3_exp(sigma * se3_adjoint(hg0, z)), hg0)
    world_err = _pose_distance(lhs, world)
    conj_lhs = se3_adjoint(h, geometry.perturb(xi0, z, sigma))
    conj_rhs = geometry.perturb(se3_adjoint(h, xi0), se3_adjoint(h, z), sigma)
    conj = (conj_lhs - conj_rhs).norm(dim=-1)
    return {
        "left_translation_error_mean": float(left.mean()),
        "left_translation_error_max": float(left.max()),
        "world_frame_noise_error_max": float(world_err.max()),
        "conjugation_error_max": float(conj.max()),
    }


def mean_and_spread(values: list[float]) -> dict[str, float]:
    """Mean, sample standard deviation (ddof 1) and count over seeds."""
    n = len(values)
    mean = sum(values) / n if n else math.nan
    std = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1)) if n > 1 else 0.0
    return {"mean": mean, "std": std, "n": n}


def compare_over_seeds(a: list[float], b: list[float]) -> dict[str, float | bool | str]:
    """Is the difference of the means larger than the spread over seeds? (lower is better not assumed)

    Welch's t statistic on the seed means, and the plain rule "|mean_a - mean_b| > std_a + std_b".
    With 3 seeds this is a coarse check; it is stated as such in the report.
    """
    sa, sb = mean_and_spread(a), mean_and_spread(b)
    diff = sa["mean"] - sb["mean"]
    if min(sa["n"], sb["n"]) < 2:  # one seed has no spread: a difference of means says nothing
        return {"difference": diff, "welch_t": math.nan, "larger_than_spread": False,
                "verdict": "no verdict (fewer than 2 seeds: no spread over seeds)"}
    se = math.sqrt((sa["std"] ** 2) / max(sa["n"], 1) + (sb["std"] ** 2) / max(sb["n"], 1))
    t = diff / se if se > 0 else (math.inf if diff else 0.0)
    larger = abs(diff) > (sa["std"] + sb["std"])
    return {
        "difference": diff,
        "welch_t": t,
        "larger_than_spread": bool(larger),
        "verdict": "larger than the spread over seeds" if larger else "within the spread over seeds (not significant)",
    }
