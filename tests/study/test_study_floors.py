"""The floors' empirical-exact denoiser against closed-form answers (float64)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from vla_lie_head.geometry import build_geometry
from vla_lie_head.heads.samplers import sample
from vla_lie_head.heads.schedules import build_schedule
from vla_lie_head.study.floors import empirical_denoiser, median_floor, noise_log_jacobian


@pytest.mark.parametrize("name", ["lie", "so3xr3", "euclidean", "rotmat9"])
@pytest.mark.parametrize("angle", [1e-4, 0.7, 2.9])
def test_the_density_jacobian_is_the_noise_maps_own(name: str, angle: float) -> None:
    """log|det d x_t / d z| of z -> perturb(x0, z, s) equals D log s + logdetJ(s z) - logdetJ(x_t): the part
    the posterior weights keep (logdetJ(s z_j)) is the map's own, near 0 and near pi included."""
    geo = build_geometry(name)
    gen = torch.Generator().manual_seed(int(angle * 1000))
    d = geo.state_dim
    x0 = torch.randn(d, generator=gen, dtype=torch.float64) * 0.5
    if name in ("lie", "so3xr3", "euclidean"):
        x0[0:3] = x0[0:3] / torch.linalg.vector_norm(x0[0:3]) * 0.4
    z = torch.randn(d, generator=gen, dtype=torch.float64)
    s = 0.5
    if name in ("lie", "so3xr3"):
        z[0:3] = z[0:3] / torch.linalg.vector_norm(z[0:3]) * angle / s      # |s z_omega| = angle
    jac = torch.autograd.functional.jacobian(lambda zz: geo.perturb(x0, zz, s), z)
    log_det = torch.linalg.slogdet(jac)[1]
    x_t = geo.perturb(x0, z, s)
    expected = d * math.log(s) + noise_log_jacobian(geo, s * z) - noise_log_jacobian(geo, x_t)
    assert float(log_det) == pytest.approx(float(expected), abs=1e-8)
    assert torch.allclose(geo.relative(x0, x_t), s * z, atol=1e-10)   # the map run backwards


def test_a_large_gaussian_bank_gives_the_closed_form_posterior_mean() -> None:
    """Euclidean, x0 ~ N(m, j^2 I): E[z | x_t] = s (x_t - m) / (j^2 + s^2)."""
    geo, sched = build_geometry("euclidean"), build_schedule("ve", 0.02, 2.0)
    gen = torch.Generator().manual_seed(0)
    m, j = torch.tensor([0.3, -0.2, 0.1, 0.5, 0.0, -0.4], dtype=torch.float64), 0.2
    bank = (m + j * torch.randn(1, 40000, 1, 6, generator=gen, dtype=torch.float64))
    x_t = (m + 0.3 * torch.randn(8, 1, 6, generator=gen, dtype=torch.float64))
    t = torch.full((8,), 0.8, dtype=torch.float64)
    s = float(sched.coefficients(t)[1][0])
    got = empirical_denoiser(geo, sched, bank, repeats=8)(x_t, t)
    expected = s * (x_t - m) / (j**2 + s**2)
    assert torch.allclose(got, expected, atol=0.02)


@pytest.mark.parametrize("name", ["lie", "so3xr3", "rot6d"])
def test_a_one_point_bank_is_an_oracle_and_the_sampler_returns_it(name: str) -> None:
    geo, sched = build_geometry(name, rot_scale=math.pi), build_schedule("ve", 0.02, 0.9)
    R = build_geometry("euclidean").state_to_pose(torch.tensor([[2.8, 0.5, -0.3, 0.1, 0.2, 0.3]],
                                                               dtype=torch.float64))[0]
    x0 = geo.pose_to_state(R, torch.tensor([[0.1, -0.2, 0.3]], dtype=torch.float64))      # near the cut
    bank = x0[None, None].expand(1, 1, 2, -1).contiguous()                                # (N=1, M=1, H=2, D)
    out, _ = sample(geo, sched, empirical_denoiser(geo, sched, bank, repeats=3), (3, 2, geo.state_dim),
                    num_steps=10, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    Rh, ph = geo.state_to_pose(out)
    R0, p0 = geo.state_to_pose(x0)
    assert torch.allclose(Rh, R0.expand_as(Rh), atol=1e-6) and torch.allclose(ph, p0.expand_as(ph), atol=1e-6)


def test_the_median_floor_is_the_per_dimension_median() -> None:
    bank = np.arange(3 * 5 * 2 * 7, dtype=np.float64).reshape(3, 5, 2, 7)
    out = median_floor(bank, 4)
    assert out.shape == (3, 4, 2, 7) and np.array_equal(out[:, 1], bank[:, 2])


def test_the_floor_cache_keeps_each_floor_the_moment_it_exists(tmp_path):
    """A report interrupted between floors keeps the finished ones; a report keeps only the floors it used."""
    from vla_lie_head.study.runner import FloorCache

    cache = FloorCache(tmp_path / "floors.json")
    cache.get("a/x/1", lambda: {"energy_distance": 0.1})
    assert FloorCache(tmp_path / "floors.json").data == {"a/x/1": {"energy_distance": 0.1}}  # on disk already

    def boom():
        raise KeyboardInterrupt
    again = FloorCache(tmp_path / "floors.json")
    try:
        again.get("a/x/1", boom)                         # cached: not recomputed
        again.get("b/y/2", boom)                         # interrupted mid-computation
    except KeyboardInterrupt:
        pass
    assert FloorCache(tmp_path / "floors.json").data == {"a/x/1": {"energy_distance": 0.1}}
    final = FloorCache(tmp_path / "floors.json")
    final.get("c/z/3", lambda: {"energy_distance": 0.3})
    final.save()
    assert set(FloorCache(tmp_path / "floors.json").data) == {"c/z/3"}
