"""The split sampler of ``study/hybrid.py``: routing by level, and its ends reproduce the head and the floor."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vla_lie_head.heads.schedules import build_schedule
from vla_lie_head.study.evaluate import TEST_SEED, EvalConfig, make_test_set, sample_metrics
from vla_lie_head.study.hybrid import hybrid_study, inference_levels, level_of, split_denoiser


def _t_of(s: float, s_min: float = 0.02, s_max: float = 1.0) -> torch.Tensor:
    return torch.full((3,), float(np.log(s / s_min) / np.log(s_max / s_min)))


def test_split_denoiser_routes_each_call_by_its_level():
    sched = build_schedule("ve", 0.02, 1.0)
    high = lambda x, t: torch.ones_like(x)          # noqa: E731
    low = lambda x, t: -torch.ones_like(x)          # noqa: E731
    d = split_denoiser(high, low, sched, 0.3)
    x = torch.zeros(3, 2, 6)
    assert level_of(sched, _t_of(0.5)) == pytest.approx(0.5)
    assert float(d(x, _t_of(0.5)).mean()) == 1.0
    assert float(d(x, _t_of(0.3)).mean()) == -1.0   # the switch level itself goes to ``low``
    assert float(d(x, _t_of(0.1)).mean()) == -1.0
    levels = inference_levels(sched, 10)
    assert levels[0] == pytest.approx(1.0) and 0.02 < levels[-1] < 0.05   # K levels from sigma_max down
    assert all(a > b for a, b in zip(levels, levels[1:]))


@pytest.mark.parametrize("head", ["rotmat9", "euclidean"])
def test_hybrid_ends_are_the_head_and_its_floor(head):
    """``head`` alone reproduces the study's own deterministic samples of the run (same seed); a switch above
    sigma_max is the exact denoiser everywhere (= the ``exact`` variant, which commits to delta's modes);
    one below sigma_min is the head everywhere."""
    from vla_lie_head.study.diagnose import trained_policy
    from vla_lie_head.study.train import sample_chunks

    policy, task, cfg = trained_policy(2, "configs/study_adaln.yaml", head)
    ev = EvalConfig(test_scenes=8, test_truth=16, num_samples=8, num_inference_steps=10)
    results, gaps = hybrid_study(policy, task, ev, switches=(100.0, 1e-4), bank=64, seed=TEST_SEED)
    by = {r.variant: r.metrics for r in results}
    test = make_test_set(task, ev)
    own = sample_chunks(policy, test.scenes.obs, ev.num_samples, ev.num_inference_steps, TEST_SEED,
                        sampler="deterministic")
    assert by["head"]["energy_distance"] == pytest.approx(sample_metrics(task, test, own)["energy_distance"],
                                                          abs=1e-6)
    assert by["head>100.0/exact<=100.0"] == by["exact"]
    assert by["exact>100.0/head<=100.0"] == by["head"]
    assert by["head>0.0001/exact<=0.0001"] == by["head"]
    assert by["exact"]["coverage"] == 1.0
    assert by["exact"]["energy_distance"] < by["head"]["energy_distance"]   # a 2-step head against its floor
    assert [g["s"] for g in gaps] == pytest.approx(inference_levels(policy.head.schedule, 10))
    assert all(g["gap_rot"] > 0 and np.isfinite(g["gap_trans"]) for g in gaps)
    if head == "rotmat9":  # the projected variants exist for the flat rotation states only
        assert by["exact, projected each step"]["coverage"] == 1.0
        assert "head, projected each step" in by
        for g in gaps:   # training states noised from a valid pose: ~sqrt(6) off-manifold at the small levels
            assert 0 < g["off_manifold_over_s_training"] < 3.5
        assert gaps[-1]["off_manifold_over_s_training"] == pytest.approx(6 ** 0.5, rel=0.15)
    else:
        assert not any("projected" in v for v in by) and "off_manifold_over_s" not in gaps[0]
