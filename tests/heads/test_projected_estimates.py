"""Projecting the sampler's clean estimates onto valid poses (heads/projected_estimates.py)."""

from __future__ import annotations

import pytest
import torch

from vla_lie_head.geometry.registry import build_geometry
from vla_lie_head.geometry.so3 import so3_exp
from vla_lie_head.heads.projected_estimates import ProjectedEstimates, has_off_manifold_directions, project_state
from vla_lie_head.heads.samplers import reference_step


@pytest.mark.parametrize("name", ["euclidean", "lie", "so3xr3"])
def test_six_dof_states_have_nothing_to_project(name):
    geo = build_geometry(name, rot_scale=0.5)
    assert not has_off_manifold_directions(geo)
    with pytest.raises(ValueError, match="no off-manifold directions"):
        ProjectedEstimates(geo)


@pytest.mark.parametrize("name", ["rotmat9", "rot6d"])
def test_projected_clean_estimate_is_a_valid_pose_and_valid_poses_are_fixed(name):
    geo = build_geometry(name, rot_scale=0.5)
    gen = torch.Generator().manual_seed(0)
    R = so3_exp(torch.randn(64, 3, generator=gen, dtype=torch.float64))
    p = torch.randn(64, 3, generator=gen, dtype=torch.float64)
    x0 = geo.pose_to_state(R, p)
    assert torch.allclose(project_state(geo, x0), x0, atol=1e-10)        # a valid pose is its own projection
    proj = ProjectedEstimates(geo)
    x_t = geo.perturb(x0, torch.randn(x0.shape, generator=gen, dtype=torch.float64), 0.3)
    z_hat = torch.randn(x0.shape, generator=gen, dtype=torch.float64)
    est = proj.clean_estimate(x_t, z_hat, 0.3)
    flat = geo.clean_estimate(x_t, z_hat, 0.3)
    Rh = geo.raw_rotation(est)
    eye = torch.eye(3, dtype=torch.float64).expand_as(Rh)
    assert torch.allclose(Rh @ Rh.transpose(-1, -2), eye, atol=1e-10) and bool((torch.linalg.det(Rh) > 0).all())
    assert torch.equal(est[..., geo.translation], flat[..., geo.translation])   # translation untouched
    # one DDIM step through the wrapper: the next state is the projected estimate re-noised with the same z_hat
    nxt, clean = reference_step(proj, x_t, z_hat, torch.tensor(0.3), torch.tensor(0.1))
    assert torch.allclose(clean, est) and torch.allclose(nxt, est + 0.1 * z_hat)
    assert proj.state_dim == geo.state_dim and not hasattr(proj, "sampler_step")   # the reference path
