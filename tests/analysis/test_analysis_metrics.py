"""The experiment's analyses on cases with exact answers."""

import math

import pytest
import torch

from vla_lie_head.analysis.metrics import (
    chunk_action_error,
    compare_over_seeds,
    frame_covariance,
    lookahead_jitter,
    manifold_validity,
    mean_and_spread,
    mode_coverage,
)
from vla_lie_head.geometry import build_geometry, se3_exp


def test_action_error_exact_values():
    target = torch.zeros(2, 8, 7)
    pred = torch.zeros(2, 8, 7)
    pred[..., 0] = 0.3  # translation error 0.3 controller units
    pred[..., 5] = 0.2  # rotation of 0.5 * 0.2 = 0.1 rad about z
    pred[..., 6] = 1.0  # gripper disagrees (target 0 -> open)
    err = chunk_action_error(pred, target)
    assert err["rotation_error_deg"] == pytest.approx([math.degrees(0.1)] * 8, rel=1e-6)
    assert err["translation_error"] == pytest.approx([0.3] * 8)
    assert err["translation_error_m"] == pytest.approx([0.015] * 8)
    assert err["gripper_accuracy_mean"] == 0.0


def test_mode_coverage_counts_each_mode_and_the_average():
    s, h = 3, 8
    modes = torch.zeros(s, 2, h, 7)
    modes[:, 0, :, 0] = 0.8  # +x
    modes[:, 1, :, 0] = -0.8  # -x
    samples = torch.stack([modes[:, 0], modes[:, 1], modes.mean(1), modes[:, 0]], dim=1)  # (S, 4, H, 7)
    cov = mode_coverage(samples, modes)
    assert cov.near_first == pytest.approx(0.5)
    assert cov.near_second == pytest.approx(0.25)
    assert cov.near_neither == pytest.approx(0.25)
    assert cov.near_both_fraction_of_scenes == pytest.approx(1.0)


def test_manifold_validity_is_float_precision_small():
    a = torch.rand(100, 8, 7) * 2 - 1
    v = manifold_validity(a)
    assert v["orthogonality_error_max"] < 1e-5 and v["determinant_error_max"] < 1e-5


def test_lookahead_jitter_exact_angles():
    traj = [torch.zeros(1, 8, 6) for _ in range(3)]
    traj[1][..., 2] = 0.1
    traj[2][..., 2] = 0.3
    j = lookahead_jitter(traj)
    assert j == pytest.approx([math.degrees(0.1), math.degrees(0.2)], rel=1e-6)


def test_frame_covariance_exact_for_lie_not_for_euclidean():
    g = torch.Generator().manual_seed(0)
    xi0 = torch.randn(64, 6, generator=g, dtype=torch.float64) * 0.4
    z = torch.randn(64, 6, generator=g, dtype=torch.float64)
    h = se3_exp(torch.tensor([0.3, -0.8, 0.5, 0.2, 0.1, -0.4], dtype=torch.float64))
    lie = frame_covariance(build_geometry("lie"), xi0, z, 0.3, h)
    euc = frame_covariance(build_geometry("euclidean"), xi0, z, 0.3, h)
    assert lie["left_translation_error_max"] < 1e-9
    assert lie["world_frame_noise_error_max"] < 1e-9
    assert euc["left_translation_error_mean"] > 1e-2
    assert lie["conjugation_error_max"] < 1e-9 and euc["conjugation_error_max"] < 1e-9


def test_seed_statistics():
    s = mean_and_spread([1.0, 2.0, 3.0])
    assert s["mean"] == 2.0 and s["std"] == pytest.approx(1.0)
    close = compare_over_seeds([1.0, 2.0, 3.0], [1.5, 2.5, 3.5])
    assert not close["larger_than_spread"] and "not significant" in close["verdict"]
    far = compare_over_seeds([10.0, 10.1, 9.9], [1.0, 1.1, 0.9])
    assert far["larger_than_spread"]


def test_one_seed_gives_no_verdict():
    """With one seed per head there is no spread: the comparison must not call any difference significant."""
    one = compare_over_seeds([1.0], [5.0])
    assert one["larger_than_spread"] is False
    assert math.isnan(one["welch_t"])
    assert "no verdict" in one["verdict"]
