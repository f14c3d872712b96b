"""Metrics of sampled chunks against the exact true chunk distribution (float64 numpy).

The stated SE(3) metric. A chunk step is a pose ``(R, p)`` (``R = exp(rot_scale a[3:6])``, ``p = a[0:3]``
in the task's translation unit, stated per task). Two distances are used:

* **chunk geodesic distance** ``D(X, Y) = sqrt(mean_h theta_h^2 + |p_h - p'_h|^2)`` with ``theta_h`` the
  geodesic angle of ``R_h^T R'_h``: one translation unit counts as one radian. It assigns samples to
  modes (precision, coverage, mode weights).
* **chordal chunk distance** for the energy distance: the embedding ``phi(X) = [vec(R_h) / sqrt 2, p_h]_h
  / sqrt H`` is Euclidean, ``|vec(R) - vec(R')| / sqrt 2 = 2 sin(theta / 2)`` (= theta to second order,
  2 at a half turn), so the energy distance ``E = 2 E|X - Y| - E|X - X'| - E|Y - Y'|`` is a proper metric
  between distributions (zero iff they are equal). It is computed per observation with unbiased
  within-set terms (so it can be slightly negative for equal distributions) and averaged.
"""

from __future__ import annotations

import numpy as np

from .poses import actions_to_poses
from .task_base import ModeCenters


def _angle(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """Geodesic angle of ``Ra^T Rb`` (robust near 0 and pi)."""
    M = np.swapaxes(Ra, -1, -2) @ Rb
    s = 0.5 * np.stack([M[..., 2, 1] - M[..., 1, 2], M[..., 0, 2] - M[..., 2, 0], M[..., 1, 0] - M[..., 0, 1]], -1)
    c = 0.5 * (np.trace(M, axis1=-2, axis2=-1) - 1.0)
    return np.arctan2(np.linalg.norm(s, axis=-1), c)


def chunk_geodesic(a: np.ndarray, b: np.ndarray, rot_scale: float) -> np.ndarray:
    """``D`` between chunks ``(..., H, 7)`` (broadcasting) -> ``(...)``."""
    Ra, pa = actions_to_poses(a, rot_scale)
    Rb, pb = actions_to_poses(b, rot_scale)
    d2 = _angle(Ra, Rb) ** 2 + ((pa - pb) ** 2).sum(-1)
    return np.sqrt(d2.mean(-1))


def chunk_embedding(a: np.ndarray, rot_scale: float) -> np.ndarray:
    """``phi`` of chunks ``(..., H, 7)`` -> ``(..., 12 H)``."""
    R, p = actions_to_poses(a, rot_scale)
    h = a.shape[-2]
    e = np.concatenate([R.reshape(*R.shape[:-2], 9) / np.sqrt(2.0), p], -1)
    return e.reshape(*a.shape[:-2], 12 * h) / np.sqrt(h)


def _mean_pairwise(x: np.ndarray, y: np.ndarray, exclude_diagonal: bool) -> np.ndarray:
    d = np.linalg.norm(x[:, :, None] - y[:, None], axis=-1)  # (N, M, M')
    if not exclude_diagonal:
        return d.mean(axis=(1, 2))
    m = x.shape[1]
    return d.sum(axis=(1, 2)) / (m * (m - 1))


def energy_distance(samples: np.ndarray, truth: np.ndarray, rot_scale: float) -> np.ndarray:
    """Per observation, the energy distance between ``samples (N, M, H, 7)`` and ``truth (N, M', H, 7)``."""
    if samples.shape[1] < 2 or truth.shape[1] < 2:
        raise ValueError(f"energy_distance: need >= 2 samples per set, got {samples.shape[1]} and {truth.shape[1]}")
    x, y = chunk_embedding(samples, rot_scale), chunk_embedding(truth, rot_scale)
    return 2 * _mean_pairwise(x, y, False) - _mean_pairwise(x, x, True) - _mean_pairwise(y, y, True)


def mode_metrics(samples: np.ndarray, modes: ModeCenters, rot_scale: float, tolerance: float) -> dict[str, float]:
    """Precision, coverage, mode-weight error and off-mode fraction of ``samples (N, M, H, 7)``.

    Each sample goes to its nearest support point (``modes.centers``) and so to that point's mode.
    precision = mean ``D`` to the nearest support point; mode-weight error = total variation
    ``0.5 sum_k |w_hat_k - w_k|`` with ``w_hat_k`` the fraction of samples whose nearest mode is k, *without a
    tolerance* (issue 20: with one, a head's trained precision of 0.4-0.9 made it measure "within tolerance"
    more than mode weights); coverage = fraction of the true modes (weight > 0) that some sample *hits*
    (``D < tolerance``); off-mode fraction = samples that hit no mode.
    """
    valid = modes.center_mode >= 0                                                 # (N, C)
    d = chunk_geodesic(samples[:, :, None], modes.centers[:, None], rot_scale)     # (N, M, C)
    d = np.where(valid[:, None], d, np.inf)
    nearest = d.argmin(-1)
    dmin = np.take_along_axis(d, nearest[..., None], -1)[..., 0]
    mode = np.take_along_axis(modes.center_mode, nearest, 1)                       # (N, M)
    hit = dmin < tolerance
    k = modes.weights.shape[1]
    w_near = np.stack([(mode == j).mean(1) for j in range(k)], -1)                # (N, K), sums to 1
    w_hit = np.stack([(hit & (mode == j)).mean(1) for j in range(k)], -1)
    present = modes.weights > 0
    tv = 0.5 * np.abs(w_near - modes.weights).sum(-1)
    covered = (w_hit > 0) & present
    return {
        "precision": float(dmin.mean()),
        "coverage": float(covered.sum() / present.sum()),
        "mode_weight_error": float(tv.mean()),
        "off_mode_fraction": float((~hit).mean()),
    }


def l1_risk(pred: np.ndarray, truth: np.ndarray) -> float:
    """``E |a_pred - a_true|`` over the 6 pose dims, a true sample and the chunk: what ``l1`` minimizes.

    ``pred (N, H, 7)`` one chunk per observation, ``truth (N, M, H, 7)``. Its minimizer is the per-dimension
    conditional median, so a regression head wins this metric by construction (it is reported for that).
    """
    return float(np.abs(pred[:, None, :, :6] - truth[..., :6]).mean())


def orthogonality_error(R: np.ndarray) -> np.ndarray:
    """``||R^T R - I||_F`` of ``(..., 3, 3)`` matrices."""
    eye = np.eye(3)
    return np.linalg.norm(np.swapaxes(R, -1, -2) @ R - eye, axis=(-2, -1))


def consecutive_angles(rotations: list[np.ndarray]) -> list[float]:
    """Look-ahead jitter: mean geodesic angle (deg) between consecutive rotations ``(..., 3, 3)``."""
    return [float(np.rad2deg(_angle(a, b)).mean()) for a, b in zip(rotations[:-1], rotations[1:])]


def consecutive_chordal(rotations: list[np.ndarray]) -> list[float]:
    """Jitter of unprojected matrices: mean ``||A - B||_F / sqrt 2`` in degrees-equivalent (rad -> deg)."""
    return [float(np.rad2deg(np.linalg.norm(a - b, axis=(-2, -1)) / np.sqrt(2)).mean())
            for a, b in zip(rotations[:-1], rotations[1:])]
