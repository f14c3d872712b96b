"""Which noise levels cost a trained score head its modes: the head's own sampler, with the trained denoiser
at some levels and the empirical-exact one (:mod:`.floors`) at the others.

Why: ``diagnose`` measures a head's clean estimates on states noised from the truth (on the training
distribution). A sampler never sees those states after its first step; it sees its own trajectory, and a
denoiser that is a little off at the mode-deciding levels can steer the trajectory to states no training
batch held, where its later (small-level) estimates are off as well. Splitting the sampler at a level
``s_switch`` separates the two: ``head>s/exact<=s`` keeps the trained network where the mode is chosen and
hands the refinement to the exact denoiser; ``exact>s/head<=s`` the reverse. How to read them: a split that
*ends* with the exact denoiser says which mode each trajectory was heading for (its mode weights), not how close
it got -- at a small level the empirical-exact posterior over the bank is sharp and moves any state onto its
nearest bank sample, a true sample, so its precision and coverage are the floor's whatever the state was; a split
that ends with the head says what the head's own low levels cost from good states. Along the head's own
trajectory the module also records, per step, how far its clean estimate is from the exact one *at the same
state* (``on_trajectory_gap``), the
sampler-side counterpart of ``diagnose``'s on-distribution gap, and for the flat rotation states how far each
state lies from the valid poses (``off_manifold_over_s``, against the same number for training states). For
those states two more variants run the head and the exact denoiser with every step's clean estimate projected
to a valid pose (``heads/projected_estimates.py``).

Everything but the denoiser is the head's: its geometry, schedule, K, prior bank and generator seed, so
``head`` alone reproduces the head's own samples and ``exact`` alone is its floor (with this bank).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from vla_lie_head.heads.projected_estimates import ProjectedEstimates, has_off_manifold_directions, project_state
from vla_lie_head.heads.samplers import sample
from vla_lie_head.heads.schedules import NoiseSchedule, inference_times
from vla_lie_head.heads.targets import state_to_target, target_to_state

from .evaluate import TEST_SEED, EvalConfig, make_test_set, sample_metrics
from .floors import empirical_denoiser
from .task_base import StudyTask

Denoiser = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


def level_of(schedule: NoiseSchedule, t: torch.Tensor) -> float:
    """The noise level ``s`` of one sampler call (every row of a call shares its ``t``)."""
    _, s = schedule.coefficients(t[:1].double())
    return float(s.reshape(-1)[0])


def split_denoiser(high: Denoiser, low: Denoiser, schedule: NoiseSchedule, s_switch: float) -> Denoiser:
    """``high`` at levels ``s > s_switch``, ``low`` at ``s <= s_switch`` (one call = one level)."""

    def denoise(x_t: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        return (high if level_of(schedule, t) > s_switch else low)(x_t, t)

    return denoise


@dataclass
class HybridResult:
    variant: str
    metrics: dict[str, float]


def off_manifold_over_s(geometry, x: torch.Tensor, s: float) -> float:
    """RMS (over chunks and steps) distance of ``x`` from the nearest valid pose's state, in units of ``s``.

    For a state noised from a valid pose at a small level this is ~ sqrt(number of off-manifold directions)
    (rotmat9: 6, rot6d: 3): the yardstick for a sampler trajectory's states."""
    d = (x - project_state(geometry, x)).pow(2).sum(-1).mean().sqrt()
    return float(d) / s


def _gap_recorder(head: Denoiser, exact: Denoiser, geometry, schedule: NoiseSchedule, rows: list[dict]) -> Denoiser:
    """The head's denoiser, recording per call the distance of its clean estimate from the exact one."""

    def denoise(x_t: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        z_head = head(x_t, t)
        s = level_of(schedule, t)
        x = x_t.double()
        a = geometry.clean_estimate(x, z_head.double(), s)
        b = geometry.clean_estimate(x, exact(x, t.double()), s)
        rot, trans = geometry.distance(a, b)
        row = {"s": s, "gap_rot": float(rot.pow(2).mean().sqrt()), "gap_trans": float(trans.pow(2).mean().sqrt())}
        if has_off_manifold_directions(geometry):
            row["off_manifold_over_s"] = off_manifold_over_s(geometry, x, s)
        rows.append(row)
        return z_head

    return denoise


def hybrid_study(policy, task: StudyTask, eval_cfg: EvalConfig, switches: tuple[float, ...] = (0.05, 0.15, 0.4),
                 bank: int = 256, seed: int = TEST_SEED) -> tuple[list[HybridResult], list[dict]]:
    """Sample the test set with every variant (``head``, ``exact``, and both splits at each ``s_switch``) and
    score each with the study's own metrics; returns the variants and the head's on-trajectory gaps.

    ``seed`` seeds the sampler's noise; ``TEST_SEED + training seed`` is what ``evaluate_policy`` uses, so the
    ``head`` variant then reproduces the study's deterministic-sampler samples of that run."""
    head = policy.head
    if head.cfg.sigma_in_data_std:
        raise ValueError("hybrid_study: the empirical-exact denoiser assumes isotropic noise (sigma_in_data_std off)")
    test = make_test_set(task, eval_cfg)
    n, m = test.scenes.obs.shape[0], eval_cfg.num_samples
    rng = np.random.default_rng(TEST_SEED + 1)   # the floor bank: its own draw, not the scored truth
    bank_states = target_to_state(head.geometry, torch.as_tensor(task.sample_truth(test.scenes, bank, rng)),
                                  head.cfg.target)
    exact = empirical_denoiser(head.geometry, head.schedule, bank_states, m)
    with torch.no_grad():
        cond = head.encode(policy.encoder(torch.as_tensor(np.repeat(test.scenes.obs, m, 0))))

    def net(x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        return head.denoise(cond, x, t)

    gaps: list[dict] = []
    variants: dict[str, Denoiser] = {"head": _gap_recorder(net, exact, head.geometry, head.schedule, gaps),
                                     "exact": exact}
    for s in switches:
        variants[f"head>{s}/exact<={s}"] = split_denoiser(net, exact, head.schedule, s)
        variants[f"exact>{s}/head<={s}"] = split_denoiser(exact, net, head.schedule, s)
    projected = has_off_manifold_directions(head.geometry)
    if projected:  # the same two denoisers with every step's clean estimate projected to a valid pose
        variants["head, projected each step"] = net
        variants["exact, projected each step"] = exact
    results = []
    for name, denoise in variants.items():
        geometry = ProjectedEstimates(head.noise_geometry) if name.endswith("projected each step") \
            else head.noise_geometry
        with torch.no_grad():
            x0, _ = sample(geometry, head.schedule, denoise, (n * m, head.chunk_size, head.state_dim),
                           num_steps=eval_cfg.num_inference_steps, generator=torch.Generator().manual_seed(seed),
                           **head.sampler_prior())
        pose = state_to_target(head.geometry, x0.double(), head.cfg.target).numpy()
        chunk = np.concatenate([pose, np.ones(pose.shape[:-1] + (1,))], -1).reshape(n, m, head.chunk_size, 7)
        metrics = sample_metrics(task, test, chunk)
        results.append(HybridResult(name, {k: metrics[k] for k in
                                           ("energy_distance", "coverage", "precision", "mode_weight_error")}))
    if projected:  # the yardstick: states noised from the bank at the same levels
        gen = torch.Generator().manual_seed(seed)
        x0 = bank_states[:, 0].repeat_interleave(m, 0)
        for g in gaps:
            g["off_manifold_over_s_training"] = off_manifold_over_s(
                head.geometry, head.geometry.perturb(x0, torch.randn(x0.shape, generator=gen, dtype=x0.dtype),
                                                     g["s"]), g["s"])
    return results, gaps


def inference_levels(schedule: NoiseSchedule, num_steps: int) -> list[float]:
    """The K levels the sampler visits (for reading the switches against)."""
    return [level_of(schedule, t[None]) for t in inference_times(num_steps)]


__all__ = ["HybridResult", "hybrid_study", "inference_levels", "level_of", "split_denoiser"]

