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


@pytest.mark.parametrize("name", ["euclidean", "lie", "rotmat9", "rot6d"])
def test_geometry_level_errors_oracle_and_identity_denoisers(name):
    """Any geometry's diagnostic: its own empirical-exact denoiser has no gap to the exact column; a denoiser
    that predicts no noise returns x_t itself, whose error at a small level is the noise's own size."""
    from vla_lie_head.geometry.registry import build_geometry
    from vla_lie_head.heads.targets import target_to_state
    from vla_lie_head.study.diagnose import geometry_level_errors
    from vla_lie_head.study.floors import empirical_denoiser

    task, geo, sched = DeltaTask(), build_geometry(name, rot_scale=0.5), build_schedule("ve", 0.02, 0.933)
    rng = np.random.default_rng(5)   # the scenes and bank geometry_level_errors draws from seed 5
    scenes = task.draw_scenes(32, rng)
    bank = target_to_state(geo, torch.as_tensor(task.sample_truth(scenes, 64, rng), dtype=torch.float64), "delta")
    exact = empirical_denoiser(geo, sched, bank, 1)
    levels = (0.05, 0.4, 2.0)        # 2.0 > sigma_max: skipped
    rows = geometry_level_errors(lambda x, t: exact(x.double(), t).float(), geo, sched, task, 32, 64, levels)
    assert [r["s"] for r in rows] == [0.05, 0.4]
    for r in rows:
        assert r["gap_rot"] < 1e-5 and r["gap_trans"] < 1e-5
        assert r["head_rot"] == pytest.approx(r["exact_rot"], rel=1e-4)
    assert rows[1]["exact_rot"] < 3 * task.cfg.jitter_rot   # s = 0.4: the bank's posterior has chosen the mode
    ident = geometry_level_errors(lambda x, t: torch.zeros_like(x), geo, sched, task, 32, 64, levels)
    if name in ("euclidean", "lie"):  # x_t = x0 moved by s z in 3 rotation dims: RMS angle ~ s sqrt(3)
        assert ident[0]["head_rot"] == pytest.approx(0.05 * 3**0.5, rel=0.1)
    assert ident[1]["gap_rot"] > 10 * rows[1]["gap_rot"] + 0.1


def test_trained_head_errors_map_levels_through_the_heads_own_schedule(monkeypatch):
    """The sampler rule sets each head's sigma_max (euclidean on delta: 1.22, not the config's 1.0); the
    diagnostic must give the head the t of the level it trained on, so it reads the range off the head."""
    import vla_lie_head.study.diagnose as diagnose

    seen = {}

    def capture(denoise, task, n, sigma_min, sigma_max):
        seen.update(sigma_min=sigma_min, sigma_max=sigma_max)
        return []

    monkeypatch.setattr(diagnose, "level_errors", capture)
    diagnose.trained_head_errors(2, "configs/study.yaml", "euclidean")
    assert seen["sigma_min"] == pytest.approx(0.02)
    assert seen["sigma_max"] > 1.1          # the rule's 3 data stds of delta's state, not the default 1.0
