"""Does a ``delta`` head choose between its scene's modes, or follow the noisy state?

Two measurements that say *what* is wrong with imprecise delta samples before anyone guesses why (issue 20: the
flat-rotation heads' samples sat 0.38 from every mode while their mode weights were right):

* :func:`chunk_decomposition` splits a sample's distance from its mode into what the chunk's 8 steps share (an
  *offset*: the chunk beside its mode, and how much of it is a shrinkage, the ``slope`` of the sample on its mode)
  and what they do not (*scatter*, and *chimeras*: steps of one chunk nearest different modes);
* :func:`trust_weights` feeds the denoiser a state that says nothing about the scene (another scene's true chunk,
  noised at a level, which is what a sampler's first state is) with this scene's conditioning, and regresses the
  clean estimate on the exact denoiser's estimate and on that other scene's chunk: an exact denoiser gets
  ``(w_exact, w_state) = (1, 0)``; ``w_state > 0`` is a head that believes the state more than the posterior does
  -- the signature of a linear (Gaussian-approximation) posterior between the state and the modes' mean instead of
  a choice between the modes.

Everything in delta's per-step twist coordinates ``(omega, v)``, where for rotations this small distances agree with
the geodesic ones to ~1%.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import torch

from vla_lie_head.geometry.action_geometry import ActionGeometry
from vla_lie_head.heads.samplers import sample
from vla_lie_head.heads.schedules import NoiseSchedule, VESchedule
from vla_lie_head.heads.targets import state_to_target, target_to_state

from .diagnose import sigma_range
from .floors import empirical_denoiser
from .task_delta import DeltaTask

Denoiser = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


def twists(actions: np.ndarray, rot_scale: float) -> np.ndarray:
    """``(..., 7)`` delta actions -> ``(..., 6)`` per-step twists ``(omega, v)``."""
    return np.concatenate([rot_scale * actions[..., 3:6], actions[..., 0:3]], -1)


def state_twists(geometry: ActionGeometry, states: torch.Tensor, rot_scale: float) -> np.ndarray:
    """A geometry's delta states ``(..., D)`` -> per-step twists ``(..., 6)`` (flat rotations projected first)."""
    pose = state_to_target(geometry, states.double(), "delta").numpy()
    return twists(np.concatenate([pose, np.zeros(pose.shape[:-1] + (1,))], -1), rot_scale)


def slopes(x: np.ndarray, a: np.ndarray) -> dict[str, float]:
    """Least-squares slope of ``x (n, 6)`` on ``a (n, 6)`` per dim, averaged over the rotation and the translation
    dims (1: ``x`` follows ``a``; < 1: shrunk toward the data's mean), and the RMS error of each block."""
    k = [np.polyfit(a[:, j], x[:, j], 1)[0] for j in range(6)]
    e = (x - a) ** 2
    return {"slope_rot": float(np.mean(k[:3])), "slope_trans": float(np.mean(k[3:])),
            "err_rot": float(np.sqrt(e[:, :3].sum(-1).mean())), "err_trans": float(np.sqrt(e[:, 3:].sum(-1).mean()))}


def nearest_mode(x: np.ndarray, modes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For chunks' mean steps ``x (N, M, 6)`` and ``modes (N, K, 6)``: each one's nearest mode's twist
    ``(N, M, 6)`` and its index ``(N, M)``."""
    near = np.linalg.norm(x[:, :, None] - modes[:, None], axis=-1).argmin(-1)
    return modes[np.arange(len(modes))[:, None], near], near


def chunk_decomposition(x: np.ndarray, modes: np.ndarray) -> dict[str, float]:
    """Sampled chunks ``x (N, M, H, 6)`` against two modes per scene ``modes (N, 2, 6)``.

    ``step_agreement``: fraction of chunks whose steps all have one nearest mode; ``step_precision``: mean distance
    of a step from its nearest mode; ``offset``: mean distance of a chunk's mean step from its nearest mode;
    ``scatter``: RMS distance of the steps from their chunk's mean step; ``along`` / ``across``: the offset's mean
    fraction of the way to the other mode and its RMS part off that line; ``slope_rot`` / ``slope_trans``: the
    chunk's mean step regressed on its nearest mode (:func:`slopes`); ``part_agreement``: :func:`part_agreement`.
    """
    if modes.shape[1] != 2:
        raise ValueError(f"chunk_decomposition: expected two modes per scene, got {modes.shape[1]}")
    d_step = np.linalg.norm(x[:, :, None] - modes[:, None, :, None], axis=-1)     # (N, M, 2, H)
    nearest = d_step.argmin(2)
    mean_step = x.mean(2)                                                          # (N, M, 6)
    a, near = nearest_mode(mean_step, modes)
    b = modes[np.arange(len(modes))[:, None], 1 - near]
    off, ab = mean_step - a, b - a
    frac = (off * ab).sum(-1) / (ab * ab).sum(-1)
    across = off - frac[..., None] * ab
    sl = slopes(mean_step.reshape(-1, 6), a.reshape(-1, 6))
    return {"step_agreement": float((nearest == nearest[..., :1]).all(-1).mean()),
            "part_agreement": part_agreement(mean_step, modes),
            "step_precision": float(d_step.min(2).mean()), "offset": float(np.linalg.norm(off, axis=-1).mean()),
            "scatter": float(np.sqrt(((x - mean_step[:, :, None]) ** 2).sum(-1).mean())),
            "along": float(frac.mean()), "across": float(np.sqrt((across**2).sum(-1).mean())),
            "slope_rot": sl["slope_rot"], "slope_trans": sl["slope_trans"]}


def part_agreement(mean_step: np.ndarray, modes: np.ndarray, min_part_separation: float = 0.2) -> float:
    """Fraction of chunks whose rotation and translation are nearest the *same* mode (one joint choice; 0.5: the
    two parts choose independently), over the scenes whose modes differ by ``min_part_separation`` in both parts
    (elsewhere one part cannot tell the modes apart). ``mean_step (N, M, 6)``, ``modes (N, 2, 6)``; NaN if none."""
    def nearest(part: slice) -> np.ndarray:
        return np.linalg.norm(mean_step[:, :, None, part] - modes[:, None, :, part], axis=-1).argmin(-1)

    sep = [np.linalg.norm(modes[:, 0, p] - modes[:, 1, p], axis=-1) for p in (slice(0, 3), slice(3, 6))]
    both = (sep[0] > min_part_separation) & (sep[1] > min_part_separation)
    same = nearest(slice(0, 3)) == nearest(slice(3, 6))
    return float(same[both].mean()) if both.any() else float("nan")


def trust_weights(denoiser_for: Callable[[np.ndarray], Denoiser], geometry: ActionGeometry, schedule: NoiseSchedule,
                  task: DeltaTask, levels: list[float], n: int = 256, bank: int = 256, seed: int = 5) -> list[dict]:
    """Per level ``s``: ``(w_exact, w_state)`` for the rotation and the translation dims (module docstring).

    ``denoiser_for(obs (n, obs_dim))`` returns the head's ``denoise(x_t (n, H, D) float32, t (n,)) -> z_hat`` for
    the ``n`` scenes drawn from ``seed`` (:func:`draw_trust_scenes`); scene ``i``'s state is scene ``i - 1``'s first
    true chunk noised at ``s`` with the geometry's own map; the exact estimate is
    :func:`.floors.empirical_denoiser`'s with ``bank`` truth samples of scene ``i``."""
    scenes, truth = draw_trust_scenes(task, n, bank, seed)
    denoise = denoiser_for(scenes.obs)
    states = target_to_state(geometry, truth, "delta")
    exact = empirical_denoiser(geometry, schedule, states, 1)
    other = states[np.roll(np.arange(n), 1), 0]
    s_min, s_max = sigma_range(schedule)
    gen = torch.Generator().manual_seed(seed)
    o = state_twists(geometry, other, task.rot_scale).reshape(-1, 6)
    rows = []
    for s in levels:
        x_t = geometry.perturb(other, torch.randn(other.shape, generator=gen, dtype=torch.float64), s)
        t = torch.full((n,), math.log(s / s_min) / math.log(s_max / s_min), dtype=torch.float64)
        with torch.no_grad():
            head = geometry.clean_estimate(x_t, denoise(x_t.float(), t.float()).double(), s)
        ex = geometry.clean_estimate(x_t, exact(x_t, t), s)
        y = state_twists(geometry, head, task.rot_scale).reshape(-1, 6)
        e = state_twists(geometry, ex, task.rot_scale).reshape(-1, 6)
        w = np.array([np.linalg.lstsq(np.stack([e[:, j], o[:, j], np.ones(len(y))], -1), y[:, j], rcond=None)[0][:2]
                      for j in range(6)])
        rows.append({"s": s, "w_exact_rot": float(w[:3, 0].mean()), "w_state_rot": float(w[:3, 1].mean()),
                     "w_exact_trans": float(w[3:, 0].mean()), "w_state_trans": float(w[3:, 1].mean())})
    return rows


def draw_trust_scenes(task: DeltaTask, n: int, bank: int, seed: int):
    """The scenes and their ``bank`` truth samples ``(n, bank, H, 7)`` float64 that :func:`trust_weights` uses."""
    rng = np.random.default_rng(seed)
    scenes = task.draw_scenes(n, rng)
    return scenes, torch.as_tensor(task.sample_truth(scenes, bank, rng), dtype=torch.float64)


def linear_posterior_denoiser(bank: torch.Tensor, schedule: NoiseSchedule, repeats: int) -> Denoiser:
    """The best denoiser that is *linear* in the state, per scene: ``E[x0 | x_t]`` for a Gaussian with each scene's
    bank mean and covariance over the whole chunk (``H D`` numbers), ``x_t = x0 + s z`` (flat geometries only).

    ``bank (N, M, H, D)``; ``(x_t (B, H, D), t (B,)) -> z_hat = s (Sigma + s^2 I)^-1 (x_t - mu)`` for
    ``B = N * repeats`` (scene-major). A network that never learns to choose between a scene's modes can at best be
    this: its samples' score is the *no-choice floor* beside the head's true one."""
    if not isinstance(schedule, VESchedule):
        raise ValueError("linear_posterior_denoiser: written for the VE schedule (x_t = x0 + s z)")
    n, m, h, d = bank.shape
    flat = bank.double().reshape(n, m, h * d)
    mu = flat.mean(1)
    centred = flat - mu[:, None]
    lam, u = torch.linalg.eigh(centred.transpose(1, 2) @ centred / (m - 1))          # (N, HD), (N, HD, HD)
    lam = lam.clamp_min(0.0)

    def denoise(x_t: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        _, s = schedule.coefficients(t.double())
        scene = torch.arange(x_t.shape[0]) // repeats
        r = x_t.double().reshape(x_t.shape[0], h * d) - mu[scene]
        c = (u[scene].transpose(1, 2) @ r[..., None])[..., 0] / (lam[scene] + s[:, None] ** 2)
        return (s[:, None] * (u[scene] @ c[..., None])[..., 0]).reshape(x_t.shape).to(x_t.dtype)

    return denoise


def linear_floor_samples(geometry: ActionGeometry, schedule: NoiseSchedule, bank_actions: np.ndarray, target: str,
                         m: int, *, num_steps: int, prior: dict[str, torch.Tensor], grip: float, seed: int
                         ) -> np.ndarray:
    """``m`` chunks per scene from the geometry's deterministic sampler with :func:`linear_posterior_denoiser` of
    ``bank_actions (N, M, H, 7)`` -> (N, m, H, 7): :func:`.floors.floor_samples` with the no-choice denoiser."""
    if geometry.is_lie_group:
        raise ValueError(f"linear_floor_samples: {geometry.name} is not noised additively")
    n, _, h, _ = bank_actions.shape
    bank = target_to_state(geometry, torch.as_tensor(bank_actions, dtype=torch.float64), target)
    x0, _ = sample(geometry, schedule, linear_posterior_denoiser(bank, schedule, m), (n * m, h, geometry.state_dim),
                   num_steps=num_steps, eta=0.0, generator=torch.Generator().manual_seed(seed), dtype=torch.float64,
                   **{k: v.double() for k, v in prior.items()})
    pose = state_to_target(geometry, x0, target).numpy()
    return np.concatenate([pose, np.full(pose.shape[:-1] + (1,), grip)], -1).reshape(n, m, h, 7)
