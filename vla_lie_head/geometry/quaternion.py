"""Unit quaternions (w, x, y, z) <-> rotation matrices <-> axis-angle, batched and float32-accurate.

Inside the package quaternions are scalar-first (w, x, y, z). robosuite/LIBERO's ``robot0_eef_quat`` is
(x, y, z, w): convert at the boundary with :func:`xyzw_to_wxyz`. The matrix -> quaternion map uses the
largest-pivot (Shepperd) method, which is accurate for every rotation, including angles near pi, and is
the entry point of the SO(3)/SE(3) logarithms (docs/conventions.md section 10; the formulas are in ``_kernels.py``).
"""

from __future__ import annotations

import torch

from . import _kernels as K
from ._checks import check_tensor


def xyzw_to_wxyz(q: torch.Tensor) -> torch.Tensor:
    """robosuite/LIBERO (x, y, z, w) -> the package's (w, x, y, z)."""
    check_tensor(q, (4,), "q", "xyzw_to_wxyz")
    return torch.cat([q[..., 3:4], q[..., 0:3]], dim=-1)


def wxyz_to_xyzw(q: torch.Tensor) -> torch.Tensor:
    """The package's (w, x, y, z) -> robosuite/LIBERO (x, y, z, w)."""
    check_tensor(q, (4,), "q", "wxyz_to_xyzw")
    return torch.cat([q[..., 1:4], q[..., 0:1]], dim=-1)


def standardize_quaternion(q: torch.Tensor) -> torch.Tensor:
    """Pick the representative of {q, -q} with w >= 0 (q and -q are the same rotation)."""
    check_tensor(q, (4,), "q", "standardize_quaternion")
    return torch.where(q[..., :1] < 0, -q, q)


def matrix_to_quaternion(R: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) -> unit quaternions (..., 4) as (w, x, y, z) with w >= 0.

    Every row of the symmetric matrix K = 4 q q^T can be read off R; the row with the largest diagonal
    entry (4 q_i^2 >= 1) is normalized, so no division by a small number ever happens.
    """
    check_tensor(R, (3, 3), "R", "matrix_to_quaternion")
    qw, qx, qy, qz = K.matrix_to_quaternion_scaled(K.matrix_components(R, 3, 3))
    scale = torch.rsqrt(qw * qw + qx * qx + qy * qy + qz * qz) * (1.0 - 2.0 * K.step_lt(qw, 0.0))
    return K.stack_last([qw * scale, qx * scale, qy * scale, qz * scale])


def quaternion_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """Quaternions (..., 4) (w, x, y, z), not necessarily unit (they are normalized), -> (..., 3, 3)."""
    check_tensor(q, (4,), "q", "quaternion_to_matrix")
    w, x, y, z = K.components(q, 4)
    s = 2.0 / (w * w + x * x + y * y + z * z)
    xx, yy, zz = s * x * x, s * y * y, s * z * z
    xy, xz, yz = s * x * y, s * x * z, s * y * z
    wx, wy, wz = s * w * x, s * w * y, s * w * z
    entries = [1.0 - (yy + zz), xy - wz, xz + wy,
               xy + wz, 1.0 - (xx + zz), yz - wx,
               xz - wy, yz + wx, 1.0 - (xx + yy)]
    return K.stack_last(entries).unflatten(-1, (3, 3))


def axis_angle_to_quaternion(w: torch.Tensor) -> torch.Tensor:
    """Axis-angle vectors (..., 3) (angle = norm, radians) -> unit quaternions (w, x, y, z)."""
    check_tensor(w, (3,), "w", "axis_angle_to_quaternion")
    return K.stack_last(list(K.quaternion_from_rotvec(*K.components(w, 3))))


def quaternion_to_axis_angle(q: torch.Tensor, shortest: bool = True) -> torch.Tensor:
    """Quaternions (..., 4) (w, x, y, z) -> axis-angle (..., 3).

    ``shortest=True``: angle in [0, pi], q and -q give the same vector. ``shortest=False`` reproduces
    robosuite's ``quat2axisangle`` (angle ``2 acos(w)`` in [0, 2 pi], no sign flip, zeros at w = -1),
    which is how LIBERO's proprio and OpenVLA-OFT's evaluation turn ``robot0_eef_quat`` into 3 numbers:
    use it there so training and evaluation features match (remember ``xyzw_to_wxyz`` first).
    """
    check_tensor(q, (4,), "q", "quaternion_to_axis_angle")
    return K.stack_last(K.quaternion_log(tuple(K.components(q, 4)), shortest=shortest)[0])
