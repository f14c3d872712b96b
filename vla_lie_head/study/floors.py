"""Each geometry's floor: its own sampler driven by the Bayes-optimal denoiser of the true distribution.

Why: a trained head can at best reproduce ``E[z | x_t]`` of its own noising kernel (the minimizer of its
score loss). Driving the head's sampler (its K, sigma range, prior) with that denoiser gives what a perfect
network would score -- the *floor* of that geometry's instrument -- so a trained head is read as a gap to
its own floor, and settings that favour one geometry show up as floors that differ.

The denoiser is *empirical-exact*: per observation a bank of M exact truth samples ``x0_j`` (in the
geometry's state coordinates) stands for the truth, and for the noisy state ``x_t`` at level ``s``

    z_j = log(exp(x0_j)^-1 exp(x_t)) / s    (the geometry's own map run backwards: ``geometry.relative``;
                                              ``(x_t - x0_j) / s`` for the flat geometries)
    r_j ∝ N(z_j; 0, I) / |det d x_t / d z|(z_j),        z_hat = sum_j r_j z_j.

The density of ``x_t`` under right-perturbation noise carries the Jacobian of ``z -> log(g0 exp(s z))``:
``s^D det J_r(s z) / det J_r(x_t)``. The ``x_t`` factor is common to every j and cancels in ``r``, so only
``det J_r(s z_j)`` enters: for SO(3) ``det J = 2 (1 - cos theta) / theta^2 = sinc(theta / 2)^2``, for SE(3)
its square (J_r is block-triangular with two SO(3) blocks), for so3xr3 the SO(3) factor alone, for the flat
geometries 1. Only the principal preimage of ``x_t`` is counted (the rule's cap keeps the others rare).
With M -> infinity this is the exact denoiser; with one bank point it returns the exact noise (tests).

``l1`` is no sampler; its floor is the per-dimension conditional median of the bank (the minimizer of its
L1 risk), one chunk per observation.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import torch

from vla_lie_head.geometry import ActionGeometry
from vla_lie_head.heads.samplers import sample
from vla_lie_head.heads.schedules import NoiseSchedule, VESchedule
from vla_lie_head.heads.targets import state_to_target, target_to_state

Denoiser = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


def _log_sinc_half_sq(theta: torch.Tensor) -> torch.Tensor:
    """``log(2 (1 - cos theta) / theta^2) = 2 log(sin(theta/2) / (theta/2))``, stable at 0."""
    return 2.0 * torch.log(torch.sinc(theta / (2.0 * math.pi)))


def noise_log_jacobian(geometry: ActionGeometry, rel: torch.Tensor) -> torch.Tensor:
    """``log det J_r`` of the geometry's noise map at the relative state ``rel = s z`` (..., D) -> (...)."""
    if geometry.name == "lie":
        return 2.0 * _log_sinc_half_sq(torch.linalg.vector_norm(rel[..., 0:3], dim=-1))
    if geometry.name == "so3xr3":
        return _log_sinc_half_sq(torch.linalg.vector_norm(rel[..., 0:3], dim=-1))
    return torch.zeros(rel.shape[:-1], dtype=rel.dtype, device=rel.device)


def empirical_denoiser(geometry: ActionGeometry, schedule: NoiseSchedule, bank: torch.Tensor, repeats: int,
                       block: int = 16) -> Denoiser:
    """``(x_t (B, H, D), t (B,)) -> E[z | x_t]`` for ``B = N * repeats`` (scene-major) from ``bank (N, M, H, D)``.

    Computed in float64, ``block`` rows of B at a time (the pairwise maps are B x M x H elements).
    """
    if not isinstance(schedule, VESchedule):
        raise ValueError("empirical_denoiser: the floors are defined for the VE schedule (a_t = 1)")
    bank = bank.double()

    def denoise(x_t: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        _, s = schedule.coefficients(t.double())
        out = torch.empty(x_t.shape, dtype=torch.float64)
        x = x_t.double()
        for i in range(0, x.shape[0], block):
            rows = slice(i, i + block)
            scene = torch.arange(x.shape[0])[rows] // repeats
            rel = geometry.relative(bank[scene], x[rows, None])              # (b, M, H, D)
            s_b = s[rows, None, None, None]
            z = rel / s_b
            log_p = (-0.5 * (z**2).sum(-1) - noise_log_jacobian(geometry, rel)).sum(-1)   # (b, M)
            r = torch.softmax(log_p, dim=-1)
            out[rows] = (r[..., None, None] * z).sum(1)
        return out.to(x_t.dtype)

    return denoise


def floor_samples(geometry: ActionGeometry, schedule: NoiseSchedule, bank_actions: np.ndarray, target: str,
                  m: int, *, num_steps: int, eta: float, prior: dict[str, torch.Tensor], grip: float,
                  seed: int) -> np.ndarray:
    """``m`` chunks per scene from the geometry's sampler with the empirical-exact denoiser -> (N, m, H, 7).

    ``bank_actions (N, M, H, 7)``: truth samples per scene; ``prior``: the head's prior, as the sampler's
    keyword arguments (``prior_bank``, or ``prior_mean`` / ``prior_std``, or nothing).
    """
    n, _, h, _ = bank_actions.shape
    bank = target_to_state(geometry, torch.as_tensor(bank_actions, dtype=torch.float64), target)
    x0, _ = sample(geometry, schedule, empirical_denoiser(geometry, schedule, bank, m),
                   (n * m, h, geometry.state_dim), num_steps=num_steps, eta=eta,
                   generator=torch.Generator().manual_seed(seed), dtype=torch.float64,
                   **{k: v.double() for k, v in prior.items()})
    pose = state_to_target(geometry, x0, target).numpy()
    g = np.full(pose.shape[:-1] + (1,), grip)
    return np.concatenate([pose, g], -1).reshape(n, m, h, 7)


def median_floor(bank_actions: np.ndarray, m: int) -> np.ndarray:
    """l1's floor: the per-dimension median of each scene's bank, repeated ``m`` times -> (N, m, H, 7)."""
    med = np.median(bank_actions, axis=1, keepdims=True)
    return np.repeat(med, m, axis=1)


__all__ = ["empirical_denoiser", "floor_samples", "median_floor", "noise_log_jacobian"]
