"""A flat-rotation geometry whose sampler clean estimates are projected onto the valid poses at every step.

Why: ``rotmat9`` (12 numbers for 6 DOF) and ``rot6d`` (9 for 6) noise their rotation in directions that leave
SO(3). The deterministic sampler carries each step's clean estimate into the next state
(``x_next = x0_hat + s_next z_hat``), so whatever part of ``x0_hat`` lies off the manifold could be kept step
after step and drive the state where no training batch was. That was the hypothesis this wrapper tests
(``study/hybrid.py``'s projected variants); on ``delta`` it was refuted -- the trajectories stay as close to SO(3)
as training states, and projecting changes no head's coverage (``results/study_adaln/diagnose/README.md``), so no
head setting uses it. Projecting ``x0_hat`` to the nearest valid pose at every step -- the projection the last
step already applies (SVD / Gram-Schmidt) -- is the manifold analogue of clipping the clean estimate to the data
range in image diffusion (DDIM with ``clip_sample``: the clean estimate is clipped, the predicted noise kept). For a
6-D state (``euclidean``, ``lie``, ``so3xr3``) every state is a valid pose and there is nothing to project.
"""

from __future__ import annotations

from typing import Any

import torch

from vla_lie_head.geometry.action_geometry import ActionGeometry


def has_off_manifold_directions(geometry: ActionGeometry) -> bool:
    """True for the flat rotation states (more numbers than the pose's 6 degrees of freedom)."""
    return not geometry.is_lie_group and geometry.state_dim > 6


def project_state(geometry: ActionGeometry, x: torch.Tensor) -> torch.Tensor:
    """The state of the valid pose nearest ``x`` (the geometry's own decoding, re-encoded)."""
    R, p = geometry.state_to_pose(x)
    return geometry.pose_to_state(R, p, validate=False)


class ProjectedEstimates:
    """``base`` with ``clean_estimate`` followed by :func:`project_state`; everything else is ``base``'s."""

    def __init__(self, base: ActionGeometry) -> None:
        if not has_off_manifold_directions(base):
            raise ValueError(f"ProjectedEstimates: {base.name} has no off-manifold directions (state_dim "
                             f"{base.state_dim}); its clean estimates are valid poses already")
        self.base = base

    def __getattr__(self, name: str) -> Any:
        return getattr(self.base, name)

    def __repr__(self) -> str:
        return f"ProjectedEstimates({self.base!r})"

    def clean_estimate(self, x_t: torch.Tensor, z_hat: torch.Tensor, sigma) -> torch.Tensor:
        return project_state(self.base, self.base.clean_estimate(x_t, z_hat, sigma))


__all__ = ["ProjectedEstimates", "has_off_manifold_directions", "project_state"]
