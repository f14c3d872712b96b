"""SE(3) with twists xi = (omega, v) (rotation first, docs/conventions.md section 2) and homogeneous (..., 4, 4) matrices.

exp(xi) = [[exp(omega), J_l(omega) v], [0, 1]];  Ad_(R,p)(omega, v) = (R omega, R v + p x (R omega)),
so that h exp(xi) h^{-1} = exp(Ad_h xi). Everything is batched over any leading shape, elementwise,
float32-accurate (see so3.py) and autograd-safe. exp and log run the entrywise kernels of
``_kernels.py``; the action geometry chains those kernels without building 4x4 matrices.
"""

from __future__ import annotations

import torch

from . import _kernels as K
from ._checks import check_same_dtype, check_tensor
from .so3 import _hat, _vee


def se3_from_parts(R: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
    """Rotation (..., 3, 3) and translation (..., 3) -> homogeneous (..., 4, 4)."""
    check_tensor(R, (3, 3), "R", "se3_from_parts")
    check_tensor(p, (3,), "p", "se3_from_parts")
    check_same_dtype("se3_from_parts", R=R, p=p)
    return _assemble(R, p)


def _assemble(R: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
    shape = torch.broadcast_shapes(R.shape[:-2], p.shape[:-1])
    top = torch.cat([R.expand(*shape, 3, 3), p.expand(*shape, 3).unsqueeze(-1)], dim=-1)
    bottom = torch.zeros(*shape, 1, 4, dtype=R.dtype, device=R.device)
    bottom[..., 0, 3] = 1.0
    return torch.cat([top, bottom], dim=-2)


def se3_parts(T: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Homogeneous (..., 4, 4) -> (R (..., 3, 3), p (..., 3))."""
    check_tensor(T, (4, 4), "T", "se3_parts")
    return T[..., :3, :3], T[..., :3, 3]


def se3_hat(xi: torch.Tensor) -> torch.Tensor:
    """Twist (..., 6) = (omega, v) -> 4x4 Lie-algebra matrix [[hat(omega), v], [0, 0]]."""
    check_tensor(xi, (6,), "xi", "se3_hat")
    top = torch.cat([_hat(xi[..., :3]), xi[..., 3:].unsqueeze(-1)], dim=-1)
    return torch.cat([top, torch.zeros_like(top[..., :1, :])], dim=-2)


def se3_vee(X: torch.Tensor) -> torch.Tensor:
    """4x4 Lie-algebra matrix -> twist (..., 6) = (omega, v)."""
    check_tensor(X, (4, 4), "X", "se3_vee")
    return torch.cat([_vee(X[..., :3, :3]), X[..., :3, 3]], dim=-1)


def _stack_homogeneous(R: list[torch.Tensor], p: tuple) -> torch.Tensor:
    zero = torch.zeros_like(R[0])
    one = torch.ones_like(R[0])
    rows = [*R[0:3], p[0], *R[3:6], p[1], *R[6:9], p[2], zero, zero, zero, one]
    return K.stack_last(rows).unflatten(-1, (4, 4))


def se3_exp(xi: torch.Tensor) -> torch.Tensor:
    """Twist (..., 6) = (omega, v) -> homogeneous (..., 4, 4)."""
    check_tensor(xi, (6,), "xi", "se3_exp")
    c = K.components(xi, 6)
    R, p = K.se3_exp(tuple(c[:3]), tuple(c[3:]))
    return _stack_homogeneous(R, p)


def se3_log(T: torch.Tensor) -> torch.Tensor:
    """Homogeneous (..., 4, 4) -> twist (..., 6) = (omega, v); the bottom row is not read."""
    check_tensor(T, (4, 4), "T", "se3_log")
    e = K.matrix_components(T, 3, 4)
    w, v = K.se3_log([e[0], e[1], e[2], e[4], e[5], e[6], e[8], e[9], e[10]], (e[3], e[7], e[11]))
    return K.stack_last([*w, *v])


def mat3_mul(A: torch.Tensor, B: torch.Tensor) -> torch.Tensor:
    """Broadcast 3x3 product without a batched GEMM (faster on CPU for many tiny matrices)."""
    return (A.unsqueeze(-1) * B.unsqueeze(-3)).sum(-2)


def mat3_vec(A: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """Broadcast A x for (..., 3, 3) and (..., 3)."""
    return (A * x.unsqueeze(-2)).sum(-1)


def se3_compose(A: torch.Tensor, B: torch.Tensor) -> torch.Tensor:
    """A B for homogeneous (..., 4, 4) matrices (leading shapes broadcast)."""
    check_tensor(A, (4, 4), "A", "se3_compose")
    check_tensor(B, (4, 4), "B", "se3_compose")
    check_same_dtype("se3_compose", A=A, B=B)
    return _assemble(mat3_mul(A[..., :3, :3], B[..., :3, :3]), mat3_vec(A[..., :3, :3], B[..., :3, 3]) + A[..., :3, 3])


def se3_inverse(T: torch.Tensor) -> torch.Tensor:
    """(R, p)^{-1} = (R^T, -R^T p)."""
    check_tensor(T, (4, 4), "T", "se3_inverse")
    Rt = T[..., :3, :3].transpose(-1, -2)
    return _assemble(Rt, -mat3_vec(Rt, T[..., :3, 3]))


def se3_act(T: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """T applied to points: R x + p for T (..., 4, 4) and points (..., 3) (leading shapes broadcast)."""
    check_tensor(T, (4, 4), "T", "se3_act")
    check_tensor(points, (3,), "points", "se3_act")
    check_same_dtype("se3_act", T=T, points=points)
    return mat3_vec(T[..., :3, :3], points) + T[..., :3, 3]


def se3_adjoint_matrix(T: torch.Tensor) -> torch.Tensor:
    """Ad_T (..., 6, 6) for (omega, v) ordering: [[R, 0], [hat(p) R, R]]."""
    check_tensor(T, (4, 4), "T", "se3_adjoint_matrix")
    R, p = T[..., :3, :3], T[..., :3, 3]
    top = torch.cat([R, torch.zeros_like(R)], dim=-1)
    bottom = torch.cat([mat3_mul(_hat(p), R), R], dim=-1)
    return torch.cat([top, bottom], dim=-2)


def se3_adjoint(T: torch.Tensor, xi: torch.Tensor) -> torch.Tensor:
    """Ad_T xi = (R omega, R v + p x (R omega)) without forming the 6x6 matrix."""
    check_tensor(T, (4, 4), "T", "se3_adjoint")
    check_tensor(xi, (6,), "xi", "se3_adjoint")
    check_same_dtype("se3_adjoint", T=T, xi=xi)
    R, p = T[..., :3, :3], T[..., :3, 3]
    rw = mat3_vec(R, xi[..., :3])
    rv = mat3_vec(R, xi[..., 3:])
    rw, rv, p = torch.broadcast_tensors(rw, rv, p)
    return torch.cat([rw, rv + torch.linalg.cross(p, rw)], dim=-1)
