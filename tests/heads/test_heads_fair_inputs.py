"""Issue 20's instrument: the continuous denoiser input, L_pos on the executed position, the exact marginal prior."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from vla_lie_head.geometry import build_geometry, se3_exp
from vla_lie_head.heads.registry import build_head
from vla_lie_head.heads.samplers import bank_centers, sample
from vla_lie_head.heads.schedules import build_schedule
from vla_lie_head.heads.score import ScoreHeadConfig
from vla_lie_head.heads.targets import executed_translation
from vla_lie_head.normalization import DimensionStatistics

GEOMETRIES = ["euclidean", "lie", "so3xr3", "rotmat9", "rot6d"]


def _across_the_cut(eps: float = 1e-3) -> tuple[torch.Tensor, torch.Tensor]:
    """Two rotations 2 eps apart on either side of the axis-angle cut: rotvecs (pi - eps) u and -(pi - eps) u."""
    u = torch.tensor([0.6, -0.8, 0.0], dtype=torch.float64)
    return (math.pi - eps) * u, -(math.pi - eps) * u


@pytest.mark.parametrize("name", ["lie", "so3xr3"])
def test_the_group_embedding_is_continuous_where_principal_log_jumps(name: str) -> None:
    """Two poses 2 mrad apart on either side of the cut: principal-log states ~2 pi apart, embeddings not."""
    geo, eu = build_geometry(name), build_geometry("euclidean")
    w1, w2 = _across_the_cut()
    p = torch.tensor([0.3, 0.1, -0.2], dtype=torch.float64)
    x1 = geo.pose_to_state(eu.state_to_pose(torch.cat([w1, p]))[0], p)
    x2 = geo.pose_to_state(eu.state_to_pose(torch.cat([w2, p]))[0], p)
    assert float((x1[:3] - x2[:3]).norm()) > 6.0                         # principal log: a jump of ~2 pi
    assert float((geo.embed(x1) - geo.embed(x2)).norm()) < 0.01           # the embedding: 2 sqrt(2) mrad


def test_the_lie_embedding_is_the_group_element() -> None:
    geo = build_geometry("lie")
    x = torch.randn(7, 6, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    T = se3_exp(x)
    e = geo.embed(x)
    assert torch.allclose(e[:, :9], T[:, :3, :3].reshape(7, 9)) and torch.allclose(e[:, 9:], T[:, :3, 3])


@pytest.mark.parametrize("name", ["euclidean", "rotmat9", "rot6d"])
def test_a_flat_state_is_its_own_embedding(name: str) -> None:
    """exp of a flat axis-angle is not one-to-one past pi, so the flat geometries keep their state as it is."""
    geo = build_geometry(name)
    x = torch.randn(3, geo.state_dim, dtype=torch.float64)
    assert geo.embedding_dim == geo.state_dim and torch.equal(geo.embed(x), x)


def test_executed_translation_is_the_poses_position_for_lie_and_the_coordinate_elsewhere() -> None:
    """The issue-20 finding: lie's state translation on poses is J_l(omega)^-1 p, not p; at the cut it jumps."""
    w1, _ = _across_the_cut(0.02)
    p = torch.tensor([0.2, -0.1, 0.3], dtype=torch.float64)
    R = build_geometry("euclidean").state_to_pose(torch.cat([w1, p]))[0]
    for name in GEOMETRIES:
        geo = build_geometry(name, rot_scale=math.pi)
        x = geo.pose_to_state(R, p)
        assert torch.allclose(executed_translation(geo, x, "pose"), p, atol=1e-9)
        assert torch.equal(executed_translation(geo, x, "delta"), x[..., geo.translation])
    lie = build_geometry("lie")
    assert float((lie.pose_to_state(R, p)[3:] - p).norm()) > 0.3         # the state coordinate is not p


def _head(name: str, **kw) -> torch.nn.Module:
    acts = np.random.default_rng(0).uniform(-1, 1, (256, 4, 7)).astype(np.float32)
    stats = DimensionStatistics.from_samples(acts.reshape(-1, 7))
    cfg = {"name": name, "chunk_size": 4, "width": 32, "num_layers": 1, "num_attention_heads": 2,
           "noise_embedding_dim": 16, "gripper_hidden_dim": 16, **kw}
    return build_head(cfg, 12, stats)


@pytest.mark.parametrize("name", GEOMETRIES)
@pytest.mark.parametrize("target", ["delta", "pose"])
def test_every_geometry_trains_and_samples_with_the_fair_settings(name: str, target: str) -> None:
    head = _head(name, target=target, denoiser_input="embedding", precondition=False,
                 pos_loss_coordinates="executed", prior="marginal", prior_bank_size=64)
    assert head.denoiser.step_in.in_features == head.geometry.embedding_dim
    assert tuple(head.prior_bank.shape) == (64, 4, head.state_dim)
    feats = torch.randn(3, 4, 12)
    acts = torch.as_tensor(np.random.default_rng(1).uniform(-1, 1, (3, 4, 7)), dtype=torch.float32)
    loss, info = head.loss(feats, acts)
    loss.backward()
    assert math.isfinite(info["loss_pos"]) and head.denoiser.step_in.weight.grad is not None
    out = head.predict(feats, generator=torch.Generator().manual_seed(0))
    assert out.shape == (3, 4, 7) and torch.isfinite(out).all()


def test_executed_l_pos_is_zero_for_an_exact_position_across_the_cut_and_state_l_pos_is_not() -> None:
    """A clean estimate with the exact position and a 0.02 rad rotation error that crosses the cut pays L_pos in
    lie's state coordinates (J_l^-1 p jumps) but nothing in executed coordinates."""
    lie = build_geometry("lie", rot_scale=math.pi)
    w1, w2 = _across_the_cut(0.01)
    p = torch.tensor([[0.3, 0.2, -0.1]], dtype=torch.float64)
    eu = build_geometry("euclidean")
    x0 = lie.pose_to_state(eu.state_to_pose(torch.cat([w1[None], p], -1))[0], p)
    x0_hat = lie.pose_to_state(eu.state_to_pose(torch.cat([w2[None], p], -1))[0], p)
    state_err = float(((x0_hat[..., 3:] - x0[..., 3:]) ** 2).mean())
    exec_err = float(((executed_translation(lie, x0_hat, "pose") - executed_translation(lie, x0, "pose")) ** 2).mean())
    assert state_err > 1e-2 and exec_err < 1e-20


def test_the_embedding_input_refuses_a_state_skip_and_per_dim_noise() -> None:
    with pytest.raises(ValueError, match="precondition: false"):
        ScoreHeadConfig(name="lie", denoiser_input="embedding", precondition=True)
    with pytest.raises(ValueError, match="sigma_in_data_std"):
        ScoreHeadConfig(name="lie", denoiser_input="embedding", precondition=False, sigma_in_data_std=True)
    with pytest.raises(ValueError, match="pos_loss_coordinates"):
        ScoreHeadConfig(name="lie", pos_loss_coordinates="pose")


@pytest.mark.parametrize("name", ["euclidean", "lie"])
def test_the_marginal_prior_is_the_forward_process_at_t1(name: str) -> None:
    """The prior draw is exactly perturb(x0, eps, s_1), x0 from the bank, eps then the indices from the generator;
    with a list of generators, row b depends on generator b only (a batched call equals single calls)."""
    geo, sched = build_geometry(name), build_schedule("ve", 0.02, 0.9)
    bank = torch.randn(50, 2, 6, dtype=torch.float64, generator=torch.Generator().manual_seed(3)) * 0.3
    captured = {}

    def spy(x, t):
        captured.setdefault("x", x.clone())
        return torch.zeros_like(x)

    sample(geo, sched, spy, (4, 2, 6), num_steps=1, generator=torch.Generator().manual_seed(7),
           dtype=torch.float64, prior_bank=bank, fused=False)
    g = torch.Generator().manual_seed(7)
    eps = torch.randn((4, 2, 6), generator=g, dtype=torch.float64)
    centers = bank_centers(bank, 4, g)
    assert torch.allclose(captured["x"], geo.perturb(centers, eps, 0.9), atol=1e-12)
    gens = [torch.Generator().manual_seed(s) for s in (1, 2, 3)]
    batched, _ = sample(geo, sched, lambda x, t: torch.zeros_like(x), (3, 2, 6), num_steps=2, generator=gens,
                        dtype=torch.float64, prior_bank=bank)
    single = [sample(geo, sched, lambda x, t: torch.zeros_like(x), (1, 2, 6), num_steps=2,
                     generator=[torch.Generator().manual_seed(s)], dtype=torch.float64, prior_bank=bank)[0]
              for s in (1, 2, 3)]
    assert torch.allclose(batched, torch.cat(single), atol=1e-12)


@pytest.mark.parametrize("name", ["lie", "so3xr3"])
def test_the_group_mean_of_poses_around_a_half_turn_is_that_pose(name: str) -> None:
    """Rotations scattered symmetrically around exp((pi - 0.05) x): principal logs straddle the cut, so their
    arithmetic mean is far from every one of them; the Karcher mean is the centre."""
    geo, eu = build_geometry(name), build_geometry("euclidean")
    center = torch.tensor([math.pi - 0.05, 0, 0, 0.1, 0.2, 0.3], dtype=torch.float64)
    d = torch.randn(64, 6, dtype=torch.float64, generator=torch.Generator().manual_seed(0)) * 0.1
    pts = geo.perturb(center.expand(64, 6), torch.cat([d, -d])[:64], 1.0)
    pts = torch.cat([pts, geo.perturb(center.expand(64, 6), -d, 1.0)])
    m = geo.mean(pts)
    assert float(geo.relative(center, m).norm()) < 1e-6
    assert float(eu.relative(center, pts.mean(0)).norm()) > 0.5        # the flat mean of principal logs is off


@pytest.mark.parametrize("name", GEOMETRIES)
def test_the_tangent_skip_is_the_flat_one_for_flat_geometries_and_continuous_at_the_cut(name: str) -> None:
    head_t = _head(name, target="pose", skip="tangent", prior_bank_size=8)
    head_f = _head(name, target="pose", skip="flat", prior_bank_size=8)
    head_t.load_state_dict(head_f.state_dict(), strict=False)
    torch.nn.init.normal_(head_f.denoiser.out.weight)
    head_t.denoiser.out.weight.data.copy_(head_f.denoiser.out.weight.data)
    feats, t = torch.randn(2, 4, 12), torch.full((2,), 0.7)
    x = torch.randn(2, 4, head_f.state_dim) * 0.2
    z_t, z_f = head_t.denoise(head_t.encode(feats), x, t), head_f.denoise(head_f.encode(feats), x, t)
    if not head_t.geometry.is_lie_group:
        assert torch.equal(z_t, z_f)
        return
    # the skip part alone (zero residual): continuous across the principal-log cut, unlike the flat skip
    head_t.denoiser.out.weight.data.zero_()
    head_f.denoiser.out.weight.data.zero_()
    head_t.skip_center.copy_(torch.tensor([math.pi - 0.2, 0, 0, 0, 0, 0]))
    head_f.twist_mean.copy_(torch.tensor([math.pi - 0.2, 0, 0, 0, 0, 0]))
    w1, w2 = _across_the_cut(1e-3)
    geo = head_t.geometry
    eu = build_geometry("euclidean")
    p = torch.tensor([0.1, 0.0, 0.2], dtype=torch.float64)
    x1 = geo.pose_to_state(eu.state_to_pose(torch.cat([w1, p]))[0], p).float()
    x2 = geo.pose_to_state(eu.state_to_pose(torch.cat([w2, p]))[0], p).float()
    both = torch.stack([x1, x2])[:, None].expand(2, 4, 6).contiguous()
    for head, continuous in ((head_t, True), (head_f, False)):
        z = head.denoise(head.encode(feats), both, t)
        jump = float((z[0] - z[1]).detach().norm())
        assert (jump < 0.05) if continuous else (jump > 1.0), (head.cfg.skip, jump)


def test_the_executed_embedding_carries_the_commanded_translation_of_a_delta() -> None:
    """For lie on a delta target the denoiser sees [vec exp(omega), a[0:3]] (what OSC_POSE executes), not exp_SE3's
    translation J_l(omega) v; for pose targets, so3xr3 and the flat geometries it is the geometry's own embedding."""
    from vla_lie_head.heads.targets import denoiser_embedding, embedding_statistics

    g = torch.Generator().manual_seed(2)
    x = torch.randn(16, 6, generator=g, dtype=torch.float64) * 0.5
    lie = build_geometry("lie")
    e = denoiser_embedding(lie, x, "delta")
    torch.testing.assert_close(e[..., 9:], x[..., 3:])                                   # the commanded a[0:3]
    torch.testing.assert_close(e[..., :9], se3_exp(x)[..., :3, :3].flatten(-2))           # exp(omega)
    assert float((lie.embed(x)[..., 9:] - x[..., 3:]).abs().max()) > 0.05                  # J_l(omega) v differs
    assert torch.equal(denoiser_embedding(lie, x, "pose"), lie.embed(x))
    for name in ("so3xr3", "euclidean"):
        geo = build_geometry(name)
        torch.testing.assert_close(denoiser_embedding(geo, x, "delta"), geo.embed(x))
    stats = embedding_statistics(lie, x, "delta")
    np.testing.assert_allclose(stats.mean[9:], x[..., 3:].mean(0).numpy(), atol=1e-12)


def test_a_head_with_the_executed_embedding_standardizes_by_its_statistics() -> None:
    from vla_lie_head.heads.score import build_score_head
    from vla_lie_head.heads.targets import embedding_statistics

    acts = np.random.default_rng(0).uniform(-1, 1, (256, 4, 7)).astype(np.float32)
    stats = DimensionStatistics.from_samples(acts.reshape(-1, 7))
    states = torch.as_tensor(np.random.default_rng(1).normal(0, 0.4, (128, 4, 6)))
    cfg = ScoreHeadConfig(name="lie", chunk_size=4, width=32, num_layers=1, num_attention_heads=2,
                          noise_embedding_dim=16, gripper_hidden_dim=16, target="delta",
                          denoiser_input="executed_embedding", precondition=False)
    head = build_score_head(cfg, 12, stats, target_states=states)
    want = embedding_statistics(head.geometry, states, "delta")
    np.testing.assert_allclose(head.embed_mean.numpy(), want.mean, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(head.embed_std.numpy(), want.std, rtol=1e-6, atol=1e-7)
    assert float(np.abs(want.mean - embedding_statistics(head.geometry, states).mean).max()) > 1e-3
    with pytest.raises(ValueError, match="denoiser_input.*'pose_features'"):
        ScoreHeadConfig(name="lie", denoiser_input="pose_features")


@pytest.mark.parametrize("name", GEOMETRIES)
def test_dof_entry_weights_balance_rotation_and_translation_and_leave_six_d_states_as_the_mean(name: str) -> None:
    """``score_entry_weights: dof``: rotation and translation weigh 3 DOF each, however many numbers store them."""
    from vla_lie_head.heads.score import dof_entry_weights

    torch.manual_seed(0)
    uniform, dof = _head(name, target="pose"), _head(name, target="pose", score_entry_weights="dof")
    dof.load_state_dict(uniform.state_dict())  # the same network: only the loss's weights differ
    feats = torch.randn(5, 4, 12)
    acts = torch.as_tensor(np.random.default_rng(2).uniform(-1, 1, (5, 4, 7)), dtype=torch.float32)
    t, z = uniform.draw_training_noise(acts)
    a, b = uniform.loss_terms(feats, acts, t, z), dof.loss_terms(feats, acts, t, z)
    w = dof_entry_weights(uniform.noise_geometry)
    rotation = torch.ones(uniform.state_dim, dtype=torch.bool)
    rotation[uniform.noise_geometry.translation] = False
    assert float(w[rotation].sum()) == pytest.approx(3.0) and float(w[~rotation].sum()) == 3.0
    if uniform.state_dim == 6:
        assert torch.equal(a["loss_score"], b["loss_score"])  # exactly the mean
    else:  # recompute by hand from the per-entry errors of the same noise
        from vla_lie_head.heads.schedules import forward_noise
        from vla_lie_head.heads.targets import target_to_state

        x_t = forward_noise(uniform.noise_geometry, uniform.schedule, target_to_state(uniform.geometry, acts, "pose"),
                            z, t)
        err = (uniform.denoise(uniform.encode(feats), x_t, t) - z) ** 2
        by_block = 0.5 * (err[..., rotation].mean() + err[..., ~rotation].mean())
        assert float(b["loss_score"]) == pytest.approx(float(by_block), rel=1e-5)
        assert float(a["loss_score"]) == pytest.approx(float(err.mean()), rel=1e-6)


@pytest.mark.parametrize("name", GEOMETRIES)
def test_the_pose_embedding_is_the_nearest_valid_pose(name: str) -> None:
    """``denoiser_input: pose_embedding``: [vec R, executed translation] of the valid pose nearest the state, for
    every geometry (for lie / so3xr3 the executed embedding itself), and a head trains and samples with it."""
    from vla_lie_head.heads.targets import denoiser_embedding

    geo = build_geometry(name)
    gen = torch.Generator().manual_seed(3)
    x = geo.perturb(geo.twist_to_state(0.3 * torch.randn(16, 6, generator=gen, dtype=torch.float64)),
                    torch.randn(16, geo.state_dim, generator=gen, dtype=torch.float64), 0.5)
    e = denoiser_embedding(geo, x, "delta", pose=True)
    R = e[:, :9].reshape(16, 3, 3)
    assert torch.allclose(R @ R.transpose(-1, -2), torch.eye(3, dtype=torch.float64).expand(16, 3, 3), atol=1e-9)
    assert torch.equal(e[:, 9:], executed_translation(geo, x, "delta"))
    if geo.is_lie_group:
        assert torch.allclose(e, denoiser_embedding(geo, x, "delta"))
    head = _head(name, denoiser_input="pose_embedding", precondition=False)
    feats = torch.randn(8, 4, 12, generator=gen)
    acts = torch.rand(8, 4, 7, generator=gen) * 2 - 1
    loss, _ = head.loss(feats, acts)
    loss.backward()
    assert torch.isfinite(loss) and head.predict(feats).shape == (8, 4, 7)
