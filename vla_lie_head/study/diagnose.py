"""Where a trained ``delta`` score head falls short of the exact denoiser, noise level by noise level.

The study's ``delta`` anomaly (every score head's samples far from the true support although their energy
distance is below l1's) is read off here: at each level ``s`` the trained head's clean estimate
``x0_hat = x_t - s z_hat`` is compared with the true chunk ``x0`` and with the exact clean estimate
(:mod:`.exact`). A head whose error is near the exact one at every level samples the truth; a head that
is far from it at the middle levels (where the exact denoiser has already chosen the mode) never commits
to a mode, and its samples stay a blob between the modes.

``python -m vla_lie_head.study.diagnose --steps 1000`` trains one euclidean ``delta`` head with the study's
settings (``configs/study.yaml``) and prints the table; ``--weights runs/study/full/delta/euclidean-seed0.pt``
measures a finished study run instead. For a geometry other than euclidean's twist state (``--head rotmat9``,
``--config configs/study_adaln.yaml``) the exact column is the empirical-exact denoiser of :mod:`.floors` and
the errors are group distances of the poses (:func:`geometry_level_errors`).
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable

import numpy as np
import torch

from vla_lie_head.geometry.action_geometry import ActionGeometry
from vla_lie_head.heads.schedules import NoiseSchedule, build_schedule
from vla_lie_head.heads.targets import target_to_state

from .exact import delta_exact_denoiser
from .floors import empirical_denoiser
from .task_delta import DeltaTask

LEVELS = (0.02, 0.05, 0.1, 0.2, 0.4, 0.7, 1.0)


def level_errors(denoise: Callable[[torch.Tensor, torch.Tensor], torch.Tensor], task: DeltaTask, n: int = 256,
                 levels=LEVELS, sigma_min: float = 0.02, sigma_max: float = 1.0, seed: int = 5) -> list[dict]:
    """RMS (over chunks, steps, dims) of ``x0_hat - x0`` for ``denoise`` and for the exact denoiser, per level.

    ``denoise(x_t (n, H, 6), t (n,)) -> z_hat`` on ``n`` scenes drawn from ``seed``
    (:func:`scenes_for`), the flat twist state ``(omega, v)``; rot = the omega dims (rad), trans = v (units).
    """
    scenes, x0 = scenes_for(task, n, seed)
    sched = build_schedule("ve", sigma_min, sigma_max)
    exact = delta_exact_denoiser(task, scenes, 1, sched)
    gen = torch.Generator().manual_seed(seed)
    rows = []
    for s in levels:
        z = torch.randn(x0.shape, generator=gen, dtype=torch.float64)
        x_t = x0 + s * z
        t = torch.full((n,), math.log(s / sigma_min) / math.log(sigma_max / sigma_min), dtype=torch.float64)
        with torch.no_grad():
            net = x_t - s * denoise(x_t.float(), t.float()).double()
        ex = x_t - s * exact(x_t, t)

        def rms(d: torch.Tensor, dims: slice) -> float:
            return float(d[..., dims].pow(2).mean().sqrt())

        rows.append({"s": s, "head_rot": rms(net - x0, slice(0, 3)), "head_trans": rms(net - x0, slice(3, 6)),
                     "exact_rot": rms(ex - x0, slice(0, 3)), "exact_trans": rms(ex - x0, slice(3, 6))})
    return rows


def geometry_level_errors(denoise: Callable[[torch.Tensor, torch.Tensor], torch.Tensor], geometry: ActionGeometry,
                          schedule: NoiseSchedule, task: DeltaTask, n: int = 256, bank: int = 256,
                          levels=LEVELS, seed: int = 5) -> list[dict]:
    """Per level ``s <= sigma_max``: RMS rotation angle (rad) and translation distance (units) of the clean
    estimate from the true chunk, for ``denoise`` (``head_*``) and the empirical-exact denoiser (``exact_*``),
    and between the two (``gap_*``: how far the head's estimate is from the one that samples the truth).

    Any geometry, in its own state and noise: the exact denoiser is :func:`.floors.empirical_denoiser` of
    ``bank`` truth samples per scene, and the true chunk is the bank's first sample, so the exact column is
    exact for the bank's distribution (no closed form needed, so flat rotation states are covered too).
    """
    rng = np.random.default_rng(seed)
    scenes = task.draw_scenes(n, rng)
    truth = torch.as_tensor(task.sample_truth(scenes, bank, rng), dtype=torch.float64)     # (n, M, H, 7)
    states = target_to_state(geometry, truth, "delta")
    x0 = states[:, 0]
    exact = empirical_denoiser(geometry, schedule, states, 1)
    gen = torch.Generator().manual_seed(seed)
    s_min, s_max = sigma_range(schedule)
    rows = []
    for s in (lv for lv in levels if lv <= s_max * (1 + 1e-9)):
        x_t = geometry.perturb(x0, torch.randn(x0.shape, generator=gen, dtype=torch.float64), s)
        t = torch.full((n,), math.log(s / s_min) / math.log(s_max / s_min), dtype=torch.float64)
        with torch.no_grad():
            net = geometry.clean_estimate(x_t, denoise(x_t.float(), t.float()).double(), s)
        ex = geometry.clean_estimate(x_t, exact(x_t, t), s)
        row: dict = {"s": s}
        for name, a, b in (("head", net, x0), ("exact", ex, x0), ("gap", net, ex)):
            rot, trans = geometry.distance(a, b)
            row[f"{name}_rot"], row[f"{name}_trans"] = float(rot.pow(2).mean().sqrt()), float(trans.pow(2).mean().sqrt())
        rows.append(row)
    return rows


def sigma_range(schedule: NoiseSchedule) -> tuple[float, float]:
    """(sigma at t = 0, sigma at t = 1) of a schedule: the head's own range, so ``t`` maps to the level it trained on."""
    s_min, s_max = schedule.coefficients(torch.tensor([0.0, 1.0], dtype=torch.float64))[1]
    return float(s_min), float(s_max)


def scenes_for(task: DeltaTask, n: int, seed: int):
    """``n`` scenes and one true chunk each as flat twist states ``(n, H, 6)`` float64."""
    rng = np.random.default_rng(seed)
    scenes = task.draw_scenes(n, rng)
    a = task.sample_truth(scenes, 1, rng)[:, 0]
    return scenes, torch.as_tensor(np.concatenate([task.rot_scale * a[..., 3:6], a[..., 0:3]], -1))


def trained_policy(steps: int, config: str = "configs/study.yaml", head: str = "euclidean", seed: int = 0,
                   overrides: dict | None = None, weights: str | None = None):
    """``(policy, task, study config)``: ``head`` trained on ``delta`` with the study's settings (``steps``
    overridden, validated once at the end), or the study run's ``weights`` loaded into the same model."""
    from vla_lie_head.utils.config import from_dict, to_dict

    from .config import load_study_config
    from .runner import head_settings
    from .train import TrainConfig, train_run

    cfg = load_study_config(config)
    train = from_dict(TrainConfig, {**to_dict(cfg.train), "steps": steps, "eval_every": steps}, "train")
    settings = head_settings(cfg, "delta")
    settings["score"].update(overrides or {})
    task = cfg.task_configs.build("delta")
    if weights:  # a trained run of the study (runs/study/full/delta/<head>-seed<k>.pt): rebuild, then load
        from .model import StatePolicy

        rng = np.random.default_rng(seed)
        pool = task.draw_scenes(256, rng)
        policy = StatePolicy(task, head, pool.obs, task.sample_truth(pool, 1, rng)[:, 0], train.encoder, settings)
        policy.load_state_dict(torch.load(weights, map_location="cpu"))  # buffers: the run's own statistics
        policy.eval()
    else:
        policy, _ = train_run(task, head, seed, train, settings)
    return policy, task, cfg


def trained_head_errors(steps: int, config: str = "configs/study.yaml", head: str = "euclidean",
                        seed: int = 0, overrides: dict | None = None, weights: str | None = None,
                        empirical: bool = False) -> list[dict]:
    """Measure :func:`trained_policy`'s head: :func:`level_errors` (closed-form exact denoiser, euclidean's twist
    state) or, for any other head or with ``empirical``, :func:`geometry_level_errors`."""
    policy, task, _ = trained_policy(steps, config, head, seed, overrides, weights)
    scenes, _ = scenes_for(task, 256, 5)   # the same scenes (seed 5) as geometry_level_errors draws
    with torch.no_grad():
        cond = policy.head.encode(policy.encoder(torch.as_tensor(scenes.obs)))
    if empirical or head != "euclidean":
        if policy.head.cfg.sigma_in_data_std:
            raise ValueError("diagnose: the empirical-exact denoiser assumes isotropic noise (sigma_in_data_std off)")
        return geometry_level_errors(lambda x, t: policy.head.denoise(cond, x, t), policy.head.geometry,
                                     policy.head.schedule, task, 256)
    s_min, s_max = sigma_range(policy.head.schedule)   # the sampler rule's sigma_max, not the config's default
    return level_errors(lambda x, t: policy.head.denoise(cond, x, t), task, 256, sigma_min=s_min, sigma_max=s_max)


def hybrid_rows(steps: int, config: str, head: str, seed: int, overrides: dict | None = None,
                weights: str | None = None) -> list[dict]:
    """:func:`.hybrid.hybrid_study` of :func:`trained_policy`'s head on the study's delta test set (its eval
    settings, the sampler seeded as ``evaluate_policy`` seeds it): one row per variant, then the levels and the
    head's on-trajectory gaps."""
    from .evaluate import TEST_SEED
    from .hybrid import hybrid_study, inference_levels

    policy, task, cfg = trained_policy(steps, config, head, seed, overrides, weights)
    results, gaps = hybrid_study(policy, task, cfg.eval, seed=TEST_SEED + seed)
    rows: list[dict] = [{"variant": r.variant, **r.metrics} for r in results]
    rows.append({"levels": inference_levels(policy.head.schedule, cfg.eval.num_inference_steps)})
    rows.extend({"on_trajectory": True, **g} for g in gaps)
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--head", default="euclidean")
    p.add_argument("--set", default="{}", help="score-head overrides as JSON, e.g. '{\"width\": 128}'")
    p.add_argument("--weights", default=None, help="measure this study run's weights instead of training")
    p.add_argument("--config", default="configs/study.yaml", help="the study configuration whose settings to use")
    p.add_argument("--seed", type=int, default=0, help="the training seed")
    p.add_argument("--empirical", action="store_true",
                   help="the empirical-exact denoiser and group distances for euclidean too (comparable across heads)")
    p.add_argument("--hybrid", action="store_true",
                   help="sample the study's delta test set with the trained denoiser at some levels and the exact one "
                        "at the others (vla_lie_head/study/hybrid.py) instead of the per-level table")
    args = p.parse_args()
    torch.set_num_threads(1)
    if args.hybrid:
        for row in hybrid_rows(args.steps, args.config, args.head, args.seed, json.loads(args.set), args.weights):
            print(json.dumps({k: (round(v, 4) if isinstance(v, float) else v) for k, v in row.items()}))
        return
    for row in trained_head_errors(args.steps, args.config, args.head, args.seed, json.loads(args.set), args.weights,
                                   args.empirical):
        print(json.dumps({k: round(v, 4) for k, v in row.items()}))


if __name__ == "__main__":
    main()
