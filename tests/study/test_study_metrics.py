"""Exact answers of the study's metrics against the truth, and the seed-level statistics."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from vla_lie_head.analysis.errors import rotation_error, translation_error
from vla_lie_head.study.metrics import (chunk_geodesic, consecutive_angles, energy_distance, l1_risk, mode_metrics,
                                        orthogonality_error)
from vla_lie_head.study.poses import poses_to_actions, rotvec_to_matrix
from vla_lie_head.study.stats import compare_heads, holm, permutation_p, welch_p
from vla_lie_head.study.task_base import ModeCenters


def _pose_chunk(rotvecs, positions, rot_scale=np.pi):
    R = rotvec_to_matrix(np.asarray(rotvecs, float))
    return poses_to_actions(R, np.asarray(positions, float), rot_scale, -1.0)


def test_chunk_geodesic_near_a_half_turn_and_with_translation():
    a = _pose_chunk([[[0, 0, 0]]], [[[0, 0, 0]]])
    for theta in (1e-6, 1.0, np.pi - 1e-6):
        b = _pose_chunk([[[0, theta, 0]]], [[[0.3, 0, 0.4]]])
        assert chunk_geodesic(a, b, np.pi)[0] == pytest.approx(math.sqrt(theta**2 + 0.25), rel=1e-9)
    # opposite sides of the axis-angle cut are close on SO(3)
    c, d = _pose_chunk([[[np.pi - 0.01, 0, 0]]], [[[0, 0, 0]]]), _pose_chunk([[[-(np.pi - 0.01), 0, 0]]], [[[0, 0, 0]]])
    assert chunk_geodesic(c, d, np.pi)[0] == pytest.approx(0.02, rel=1e-6)


def test_energy_distance_point_masses():
    a = _pose_chunk([[[0, 0, 0]]], [[[0, 0, 0]]])[None]          # (1, 1, H=1, 7)
    theta = 2.0
    b = _pose_chunk([[[theta, 0, 0]]], [[[0, 0, 0]]])[None]
    x, y = np.repeat(a, 5, 1), np.repeat(b, 7, 1)
    assert energy_distance(x, x, np.pi)[0] == pytest.approx(0.0, abs=1e-12)
    # chordal: |vec(R_a) - vec(R_b)| / sqrt 2 = 2 sin(theta / 2); ED of two point masses = 2 x their distance
    assert energy_distance(x, y, np.pi)[0] == pytest.approx(2 * 2 * math.sin(theta / 2), rel=1e-9)


def test_energy_distance_is_near_zero_for_two_draws_of_one_distribution_and_not_for_a_shift():
    rng = np.random.default_rng(0)
    x = _pose_chunk(rng.normal(size=(50, 40, 2, 3)) * 0.2, rng.normal(size=(50, 40, 2, 3)))
    y = _pose_chunk(rng.normal(size=(50, 40, 2, 3)) * 0.2, rng.normal(size=(50, 40, 2, 3)))
    z = _pose_chunk(rng.normal(size=(50, 40, 2, 3)) * 0.2, rng.normal(size=(50, 40, 2, 3)) + 1.0)
    assert abs(energy_distance(x, y, np.pi).mean()) < 0.02
    assert energy_distance(x, z, np.pi).mean() > 0.3


def _two_modes():
    centers = np.stack([_pose_chunk([[0, 0, 0]], [[0, 0, 0]]), _pose_chunk([[0, 0, 2.0]], [[0.5, 0, 0]])])[None]
    return ModeCenters(centers, np.array([[0, 1]]), np.array([[0.25, 0.75]]))


def test_mode_metrics_exact_mixture_and_all_off_mode():
    modes = _two_modes()
    samples = modes.centers[:, [0, 1, 1, 1]]                     # exactly 1/4 on mode 0, 3/4 on mode 1
    m = mode_metrics(samples, modes, np.pi, tolerance=0.1)
    assert m["mode_weight_error"] == pytest.approx(0.0) and m["coverage"] == 1.0 and m["precision"] == pytest.approx(0.0)
    far = np.repeat(_pose_chunk([[0, 0, 0]], [[5.0, 0, 0]])[None, None], 4, 1)
    m = mode_metrics(far, modes, np.pi, tolerance=0.1)
    # no sample hits a mode (coverage 0, all off-mode), but mode weights assign by nearest mode without a
    # tolerance: every far sample is nearest to mode 1 (weight 0.75), so the weight error is 0.25
    assert m["off_mode_fraction"] == 1.0 and m["coverage"] == 0.0
    assert m["mode_weight_error"] == pytest.approx(0.25)
    one = modes.centers[:, [1, 1, 1, 1]]                          # only the heavier mode
    m = mode_metrics(one, modes, np.pi, tolerance=0.1)
    assert m["mode_weight_error"] == pytest.approx(0.25) and m["coverage"] == 0.5


def test_l1_risk_is_minimized_by_the_median():
    truth = np.zeros((1, 3, 1, 7))
    truth[0, 2, 0, :6] = 1.0
    assert l1_risk(np.zeros((1, 1, 7)), truth) == pytest.approx(1 / 3)
    assert l1_risk(np.full((1, 1, 7), 1 / 3), truth) > 1 / 3     # the mean is worse than the median


def test_shared_error_definition():
    a = torch.tensor([[0.1, 0.2, 0.3, 0.0, 0.0, 0.0, 1.0]], dtype=torch.float64)
    b = torch.tensor([[0.4, 0.6, 0.3, 0.0, 0.0, 0.4, -1.0]], dtype=torch.float64)
    assert float(translation_error(a, b)) == pytest.approx(0.5)
    assert float(rotation_error(a, b, rot_scale=0.5)) == pytest.approx(0.2)
    from vla_lie_head.training.validation import action_errors

    errs = action_errors(a[None].float(), b[None].float(), rot_scale=0.5)
    assert float(errs["trans_err"]) == pytest.approx(0.5, rel=1e-6)
    assert float(errs["rot_err_deg"]) == pytest.approx(math.degrees(0.2), rel=1e-5)


def test_validity_and_jitter_helpers():
    R = rotvec_to_matrix(np.array([[0.0, 0, 0.1], [0, 0, 0.3]]))
    assert orthogonality_error(R).max() < 1e-12
    assert orthogonality_error(2 * np.eye(3))[()] == pytest.approx(3 * math.sqrt(3))
    assert consecutive_angles([R[0], R[1]])[0] == pytest.approx(math.degrees(0.2))


def test_seed_statistics():
    assert permutation_p([0, 0, 0], [1, 1, 1]) == pytest.approx(2 / 20)
    assert permutation_p([0, 1, 2], [0, 1, 2]) == pytest.approx(1.0)
    assert holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    assert welch_p([1.0, 1.1, 0.9, 1.05, 0.95], [2.0, 2.1, 1.9, 2.05, 1.95]) < 1e-6
    v = compare_heads({"a": [1.0, 1.1, 0.9], "b": [2.0, 2.1, 1.9], "c": [1.0, 1.2, 0.8]}, "energy_distance", 0.05)
    assert v["best"] in ("a", "c") and not v["beyond_spread"] and "b" not in v["tied_with_best"]
    v = compare_heads({"a": [0.9, 0.8, 0.85], "b": [0.1, 0.2, 0.15]}, "coverage", 0.05)
    assert v["best"] == "a" and v["beyond_spread"]
