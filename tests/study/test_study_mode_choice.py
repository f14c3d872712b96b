"""``study/mode_choice.py``: the chunk decomposition on chunks built to each answer, and the trust regression on the
two denoisers whose answer is known (the exact one: (1, 0); one that returns its state: (0, 1))."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vla_lie_head.geometry.registry import build_geometry
from vla_lie_head.heads.schedules import build_schedule
from vla_lie_head.heads.targets import target_to_state
from vla_lie_head.study.floors import empirical_denoiser
from vla_lie_head.study.mode_choice import (chunk_decomposition, draw_trust_scenes, linear_floor_samples,
                                            linear_posterior_denoiser, part_agreement, trust_weights)
from vla_lie_head.study.task_delta import DeltaTask


def _modes(n: int = 40, seed: int = 0) -> np.ndarray:
    """(n, 2, 6) twists, the two modes of a scene 0.3-1.2 apart."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(-0.4, 0.4, (n, 6))
    d = rng.normal(size=(n, 6))
    d *= rng.uniform(0.3, 1.2, (n, 1)) / np.linalg.norm(d, axis=-1, keepdims=True)
    return np.stack([a, a + d], 1)


def _chunks(steps: np.ndarray, h: int = 8) -> np.ndarray:
    """(n, 6) one step per scene -> (n, 1, h, 6), the same step h times."""
    return np.repeat(steps[:, None, None], h, 2)


def test_a_chunk_at_its_mode_and_a_shrunk_one():
    modes = _modes()
    exact = chunk_decomposition(_chunks(modes[:, 0]), modes)
    assert exact["step_agreement"] == 1.0 and exact["offset"] == pytest.approx(0.0, abs=1e-12)
    assert exact["scatter"] == pytest.approx(0.0, abs=1e-12)
    assert exact["slope_rot"] == pytest.approx(1.0) and exact["slope_trans"] == pytest.approx(1.0)
    shrunk = chunk_decomposition(_chunks(0.9 * modes[:, 0]), modes)   # 0.1 |a| < 0.15: still nearest its mode
    assert shrunk["slope_rot"] == pytest.approx(0.9) and shrunk["slope_trans"] == pytest.approx(0.9)


def test_an_offset_across_the_modes_line_and_a_chimera():
    modes = _modes()
    ab = modes[:, 1] - modes[:, 0]
    side = np.random.default_rng(1).normal(size=ab.shape)
    side -= (side * ab).sum(-1, keepdims=True) / (ab * ab).sum(-1, keepdims=True) * ab   # orthogonal to b - a
    side *= 0.05 / np.linalg.norm(side, axis=-1, keepdims=True)
    off = chunk_decomposition(_chunks(modes[:, 0] + side), modes)
    assert off["offset"] == pytest.approx(0.05) and off["across"] == pytest.approx(0.05)
    assert off["along"] == pytest.approx(0.0, abs=1e-12) and off["step_agreement"] == 1.0
    half = np.concatenate([_chunks(modes[:, 0], 4), _chunks(modes[:, 1], 4)], 2)   # steps 0-3 at a, 4-7 at b
    chimera = chunk_decomposition(half, modes)
    assert chimera["step_agreement"] == 0.0 and chimera["step_precision"] == pytest.approx(0.0, abs=1e-12)
    assert chimera["scatter"] > 0.1
    with pytest.raises(ValueError, match="two modes"):
        chunk_decomposition(half, modes[:, :1])


@pytest.mark.parametrize("geometry_name", ["rotmat9", "euclidean"])
def test_trust_of_the_exact_denoiser_and_of_a_copying_one(geometry_name):
    task = DeltaTask()
    geo = build_geometry(geometry_name, rot_scale=task.rot_scale)
    sched = build_schedule("ve", 0.02, 1.0)
    n, bank, seed = 48, 32, 3
    _, truth = draw_trust_scenes(task, n, bank, seed)
    exact = empirical_denoiser(geo, sched, target_to_state(geo, truth, "delta"), 1)

    def exact_head(obs):   # the exact denoiser of the same scenes, called as a head is (float32 in)
        return lambda x, t: exact(x.double(), t.double())

    levels = [0.6, 0.3]
    for row in trust_weights(exact_head, geo, sched, task, levels, n=n, bank=bank, seed=seed):
        assert row["w_exact_rot"] == pytest.approx(1.0, abs=1e-4) and row["w_state_rot"] == pytest.approx(0.0, abs=1e-4)
        assert row["w_exact_trans"] == pytest.approx(1.0, abs=1e-4)
        assert row["w_state_trans"] == pytest.approx(0.0, abs=1e-4)
    copying = trust_weights(lambda obs: (lambda x, t: torch.zeros_like(x)), geo, sched, task, [0.01],
                            n=n, bank=bank, seed=seed)[0]   # z_hat = 0: the clean estimate is the state itself
    assert copying["w_state_rot"] == pytest.approx(1.0, abs=0.05)
    assert copying["w_state_trans"] == pytest.approx(1.0, abs=0.05)
    assert abs(copying["w_exact_rot"]) < 0.05 and abs(copying["w_exact_trans"]) < 0.05


def test_linear_posterior_denoiser_is_the_gaussian_posterior_of_its_bank():
    """Against a direct solve with the bank's own mean and covariance (float64), and a bank of one repeated point,
    whose posterior mean is that point at every level (z_hat = (x_t - x0) / s)."""
    sched = build_schedule("ve", 0.02, 1.0)
    gen = torch.Generator().manual_seed(0)
    bank = torch.randn(3, 50, 2, 4, generator=gen, dtype=torch.float64) * torch.tensor([0.1, 0.5, 1.0, 2.0])
    den = linear_posterior_denoiser(bank, sched, repeats=2)
    x = torch.randn(6, 2, 4, generator=gen, dtype=torch.float64)
    t = torch.tensor([0.0, 0.3, 0.5, 0.7, 0.9, 1.0], dtype=torch.float64)
    _, s = sched.coefficients(t)
    for i in range(6):
        flat = bank[i // 2].reshape(50, 8)
        mu, cov = flat.mean(0), torch.cov(flat.T)
        want = s[i] * torch.linalg.solve(cov + s[i] ** 2 * torch.eye(8, dtype=torch.float64), x[i].reshape(8) - mu)
        torch.testing.assert_close(den(x, t)[i].reshape(8), want, rtol=1e-9, atol=1e-10)
    point = torch.full((1, 10, 2, 4), 0.3, dtype=torch.float64)
    z = linear_posterior_denoiser(point, sched, repeats=6)(x, t)
    torch.testing.assert_close(z, (x - 0.3) / s[:, None, None], rtol=1e-9, atol=1e-9)
    with pytest.raises(ValueError, match="VE"):
        linear_posterior_denoiser(bank, build_schedule("vp", 0.02, 0.99), 1)


def test_linear_floor_refuses_a_group_geometry():
    task = DeltaTask()
    with pytest.raises(ValueError, match="additively"):
        linear_floor_samples(build_geometry("lie", rot_scale=task.rot_scale), build_schedule("ve", 0.02, 1.0),
                             np.zeros((1, 4, 8, 7)), "delta", 2, num_steps=2, prior={}, grip=-1.0, seed=0)


def test_part_agreement_tells_a_joint_choice_from_independent_ones():
    """Rotation and translation from one mode: 1; the rotation of one mode with the translation of the other: 0; and
    scenes whose modes share a part are left out (that part cannot tell the modes apart)."""
    modes = np.zeros((4, 2, 6))
    modes[:, 1] = [0.4, 0.0, 0.0, 0.8, 0.0, 0.0]       # both parts differ
    modes[3, 1, 3:] = 0.0                               # scene 3: the modes share their translation
    joint = np.stack([modes[:, 0], modes[:, 1]], 1)     # (N, M = 2, 6): each sample one whole mode
    crossed = np.concatenate([modes[:, :, :3], modes[:, ::-1, 3:]], -1)   # rotation of one, translation of the other
    assert part_agreement(joint, modes) == 1.0
    assert part_agreement(crossed, modes) == 0.0
    assert np.isnan(part_agreement(joint[3:], modes[3:]))
    rand = _modes()
    rand[:, 1, :3] = rand[:, 0, :3] + 0.5 * np.sign(rand[:, 0, :3] + 1e-9)   # both parts 0.5+ apart
    rand[:, 1, 3:] = rand[:, 0, 3:] - 0.5 * np.sign(rand[:, 0, 3:] + 1e-9)
    cross = np.concatenate([rand[:, :, :3], rand[:, ::-1, 3:]], -1)
    out = chunk_decomposition(np.repeat(cross[:, :, None], 8, 2), rand)
    assert out["part_agreement"] == 0.0 and out["step_agreement"] == 1.0   # steps agree: only the parts do not
