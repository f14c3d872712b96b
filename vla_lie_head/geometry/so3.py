"""SO(3): hat/vee, exp/log, left Jacobian and its inverse; batched, float32-accurate, autograd-safe.

Numerics (docs/conventions.md section 10): coefficients branch on theta^2 with 3-term Taylor series below
theta = 1e-2; (1 - cos theta) / theta^2 is computed as 2 sin^2(theta/2) / theta^2; the log goes through
a largest-pivot quaternion; every branch that is not taken gets a safe denominator (double ``where``),
so values *and* gradients are finite at theta = 0 and near pi. The formulas live in ``_kernels.py``,
written entry by entry (batched 3x3 matmuls and boolean ``where`` are slow on CPU at these sizes).
"""

from __future__ import annotations

import torch

from . import _kernels as K
from ._checks import check_tensor


def so3_hat(w: torch.Tensor) -> torch.Tensor:
    """(..., 3) -> skew-symmetric (..., 3, 3) with hat(w) x = w x x."""
    check_tensor(w, (3,), "w", "so3_hat")
    return _hat(w)


def _hat(w: torch.Tensor) -> torch.Tensor:
    x, y, z = w.unbind(-1)
    o = torch.zeros_like(x)
    return K.stack_last([o, -z, y, z, o, -x, -y, x, o]).unflatten(-1, (3, 3))


def so3_vee(W: torch.Tensor) -> torch.Tensor:
    """Skew-symmetric (..., 3, 3) -> (..., 3); reads the antisymmetric part, so vee(hat(w)) = w exactly."""
    check_tensor(W, (3, 3), "W", "so3_vee")
    return _vee(W)


def _vee(W: torch.Tensor) -> torch.Tensor:
    return 0.5 * torch.stack(
        [W[..., 2, 1] - W[..., 1, 2], W[..., 0, 2] - W[..., 2, 0], W[..., 1, 0] - W[..., 0, 1]], dim=-1
    )


def so3_exp(w: torch.Tensor) -> torch.Tensor:
    """Axis-angle / so(3) vectors (..., 3) -> rotation matrices (..., 3, 3) (Rodrigues)."""
    check_tensor(w, (3,), "w", "so3_exp")
    x, y, z = K.components(w, 3)
    a, b, _ = K.exp_coefficients(x * x + y * y + z * z)
    return K.stack_last(K.rodrigues_entries(x, y, z, a, b)).unflatten(-1, (3, 3))


def so3_log(R: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) -> (..., 3) with angle in [0, pi] (via a largest-pivot quaternion)."""
    check_tensor(R, (3, 3), "R", "so3_log")
    q = K.matrix_to_quaternion_scaled(K.matrix_components(R, 3, 3))
    return K.stack_last(K.quaternion_log(q)[0])


def rotation_angle(R: torch.Tensor) -> torch.Tensor:
    """Geodesic angle (...,) in [0, pi] of rotation matrices (..., 3, 3).

    atan2(sin, cos) with sin from the antisymmetric part and cos from the trace is accurate at every
    angle (the arccos of the trace alone loses half the digits near 0 and pi).
    """
    check_tensor(R, (3, 3), "R", "rotation_angle")
    s = _vee(R)
    cos = 0.5 * (R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1.0)
    return _angle_from_sin_cos(s, cos)


def _angle_from_sin_cos(s: torch.Tensor, cos: torch.Tensor) -> torch.Tensor:
    s2 = (s * s).sum(-1)
    zero = s2 == 0
    sin = torch.where(zero, torch.zeros_like(s2), torch.sqrt(torch.where(zero, torch.ones_like(s2), s2)))
    return torch.atan2(sin, cos)


def so3_left_jacobian(w: torch.Tensor) -> torch.Tensor:
    """J_l(w) = I + B W + C W^2: exp(w + dw) = exp(J_l(w) dw) exp(w) to first order; (..., 3, 3)."""
    check_tensor(w, (3,), "w", "so3_left_jacobian")
    x, y, z = K.components(w, 3)
    _, b, c = K.exp_coefficients(x * x + y * y + z * z)
    # I + B W + C W^2 has the same pattern as the Rodrigues entries with (A, B) -> (B, C).
    return K.stack_last(K.rodrigues_entries(x, y, z, b, c)).unflatten(-1, (3, 3))


def so3_left_jacobian_inverse(w: torch.Tensor) -> torch.Tensor:
    """J_l(w)^{-1} = I - W / 2 + D W^2 (defined for angles below 2 pi); (..., 3, 3)."""
    check_tensor(w, (3,), "w", "so3_left_jacobian_inverse")
    x, y, z = K.components(w, 3)
    t2 = x * x + y * y + z * z
    d = K.inverse_jacobian_coefficient(t2)
    return K.stack_last(K.rodrigues_entries(x, y, z, torch.full_like(t2, -0.5), d)).unflatten(-1, (3, 3))
