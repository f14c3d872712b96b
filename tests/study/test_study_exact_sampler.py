"""The study's metrics on a sampler that is exactly right: the heads' sampler driven by delta's exact denoiser."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vla_lie_head.study.evaluate import EvalConfig, make_test_set, sample_metrics
from vla_lie_head.study.exact import delta_exact_denoiser, delta_exact_samples
from vla_lie_head.study.task_delta import DeltaTask
from vla_lie_head.heads.schedules import build_schedule


def test_exact_denoiser_is_the_posterior_mean_of_the_noise():
    """At a small level the exact clean estimate of a true chunk is within the jitter of its mode."""
    task = DeltaTask()
    rng = np.random.default_rng(0)
    scenes = task.draw_scenes(4, rng)
    sched = build_schedule("ve", 0.02, 1.0)
    a = task.sample_truth(scenes, 3, rng).reshape(12, 8, 7)
    x0 = torch.as_tensor(np.concatenate([task.rot_scale * a[..., 3:6], a[..., 0:3]], -1))
    s, t = 0.3, torch.full((12,), float(np.log(0.3 / 0.02) / np.log(1.0 / 0.02)))
    z = torch.as_tensor(np.random.default_rng(1).normal(size=x0.shape))
    z_hat = delta_exact_denoiser(task, scenes, 3, sched)(x0 + s * z, t)
    x0_hat = x0 + s * z - s * z_hat
    modes = torch.as_tensor(np.repeat(scenes.params["modes"], 3, 0))           # (12, 2, 6)
    err = (x0_hat[:, None] - modes[:, :, None]).pow(2).mean((-2, -1)).min(1).values.sqrt()
    assert float(err.max()) < 0.02        # s = 0.3 is far above the jitter: the mode is recovered
    assert torch.isfinite(z_hat).all()


def test_exact_sampler_gives_truth_like_precision_and_full_coverage():
    """The metrics behave on a right sampler: precision <= the truth's, every mode hit, weights near."""
    task = DeltaTask()
    cfg = EvalConfig(test_scenes=24, test_truth=32, num_samples=24)
    test = make_test_set(task, cfg)
    rng = np.random.default_rng(3)
    pool = task.draw_scenes(4096, rng)
    prior = task.sample_truth(pool, 1, rng)[:, 0]
    truth = sample_metrics(task, test, test.reference)
    for eta in (0.0, 1.0):
        s = delta_exact_samples(task, test.scenes, 24, sigma_min=0.02, sigma_max=1.0, num_steps=10, eta=eta,
                                prior_actions=prior)
        m = sample_metrics(task, test, s)
        assert m["coverage"] == 1.0
        assert m["precision"] <= 1.2 * truth["precision"]
        assert m["off_mode_fraction"] < 0.02
        assert m["energy_distance"] < 0.15           # vs ~0.3 for every trained head at 1000 steps


def test_level_errors_of_the_exact_denoiser_equal_the_exact_column():
    """The diagnostic's two columns agree for the exact denoiser, and the exact error is the jitter at mid levels."""
    from vla_lie_head.study.diagnose import level_errors, scenes_for

    task = DeltaTask()
    scenes, _ = scenes_for(task, 64, 5)
    exact = delta_exact_denoiser(task, scenes, 1, build_schedule("ve", 0.02, 1.0))
    rows = level_errors(lambda x, t: exact(x.double(), t), task, 64, levels=(0.05, 0.4))
    for r in rows:
        assert r["head_rot"] == pytest.approx(r["exact_rot"], rel=1e-4)
        assert r["head_trans"] == pytest.approx(r["exact_trans"], rel=1e-4)
    assert rows[1]["exact_rot"] < 1.3 * task.cfg.jitter_rot     # s = 0.4: the mode is known, only jitter is left
