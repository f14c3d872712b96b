"""The exact denoiser of ``delta``'s true chunk distribution, driving the score heads' own sampler.

Why: it separates what the *sampler settings* cost (K steps, sigma_min / sigma_max, the data prior) from
what *training* costs. ``delta``'s truth is, per observation, a two-component Gaussian mixture over the
flat twist state ``x = (omega, v)`` of the chunk (``H x 6`` numbers: the mode's constant twist plus i.i.d.
jitter), so under the ``euclidean`` geometry (``x_t = x_0 + s z``, the VE schedule) its denoiser is exact
in closed form::

    E[x_0 | x_t] = sum_k r_k (m_k + j^2 / (j^2 + s^2) (x_t - m_k)),
    r_k ∝ w_k N(x_t; m_k, (j^2 + s^2) I),          z_hat = (x_t - E[x_0 | x_t]) / s.

A trained head can at best reproduce this; the metrics of its samples are the floor of the study's
sampler for that task (the ``exact denoiser`` row of the report), and a check that the metrics behave on a
sampler that is right (precision near the truth's, coverage 1). The pose tasks have no such closed form
for every geometry and get no such row.
"""

from __future__ import annotations

import numpy as np
import torch

from vla_lie_head.geometry import build_geometry
from vla_lie_head.heads.samplers import sample
from vla_lie_head.heads.schedules import build_schedule
from vla_lie_head.heads.targets import state_statistics

from .task_base import Scenes
from .task_delta import DeltaTask


def delta_exact_denoiser(task: DeltaTask, scenes: Scenes, repeats: int, schedule):
    """``(x_t (B, H, 6), t (B,)) -> z_hat`` for ``B = len(scenes) * repeats`` (scene-major), in float64."""
    c, h = task.cfg, task.chunk_size
    modes = np.repeat(scenes.params["modes"], repeats, 0)                       # (B, 2, 6) (omega, v)
    means = torch.as_tensor(np.repeat(modes[:, :, None], h, 2))                 # (B, 2, H, 6)
    log_w = torch.as_tensor(np.log(np.repeat(scenes.params["weights"], repeats, 0)))
    j2 = torch.as_tensor(np.r_[[c.jitter_rot] * 3, [c.jitter_trans] * 3] ** 2)

    def denoise(x_t: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        _, s = schedule.coefficients(t.double())
        s = s[:, None, None, None]
        x = x_t.double()[:, None]                                               # (B, 1, H, 6)
        var = j2 + s**2
        log_lik = -0.5 * ((x - means) ** 2 / var + torch.log(var)).sum((-2, -1))
        r = torch.softmax(log_lik + log_w, -1)[..., None, None]
        x0 = (r * (means + j2 / var * (x - means))).sum(1)
        return ((x_t.double() - x0) / s[:, 0]).to(x_t.dtype)

    return denoise


def delta_exact_samples(task: DeltaTask, scenes: Scenes, m: int, *, sigma_min: float, sigma_max: float,
                        num_steps: int, eta: float, prior_actions: np.ndarray | None = None,
                        seed: int = 0, prior_bank: torch.Tensor | None = None) -> np.ndarray:
    """``m`` chunks per scene from the heads' sampler with the exact denoiser -> ``(N, m, H, 7)``.

    ``prior_actions`` (training targets, ``(..., 7)``): the data prior from their exact state statistics,
    as the heads use it with ``prior: data``; ``prior_bank`` (states): the exact t = 1 marginal (``prior:
    marginal``); neither: the standard prior.
    """
    geo = build_geometry("euclidean", rot_scale=task.rot_scale)
    schedule = build_schedule("ve", sigma_min, sigma_max)
    prior = {}
    if prior_bank is not None:
        prior = {"prior_bank": prior_bank.double()}
    elif prior_actions is not None:
        st = state_statistics(geo, torch.as_tensor(prior_actions, dtype=torch.float64), "delta")
        prior = {"prior_mean": torch.as_tensor(st.mean), "prior_std": torch.as_tensor(st.std)}
    n, h = len(scenes), task.chunk_size
    x0, _ = sample(geo, schedule, delta_exact_denoiser(task, scenes, m, schedule), (n * m, h, 6),
                   num_steps=num_steps, eta=eta, generator=torch.Generator().manual_seed(seed),
                   dtype=torch.float64, **prior)
    pose = geo.state_to_action(x0).clamp(-1.0, 1.0).numpy()
    grip = np.full(pose.shape[:-1] + (1,), task.grip)
    return np.concatenate([pose, grip], -1).reshape(n, m, h, 7)


__all__ = ["delta_exact_denoiser", "delta_exact_samples"]
