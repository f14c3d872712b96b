"""How a chunk of states is noised and denoised, and how states map to actions and poses; one interface.

A geometry owns a *state* of ``state_dim`` numbers per chunk step, which the score head noises and its
denoiser predicts. The three twist geometries here share the state ``xi = (omega, v)`` (omega in
radians, rotation first, docs/conventions.md section 2) and differ only in the noising map:

* ``euclidean``: flat, ``xi + s z``;
* ``lie``: SE(3) with a right perturbation, ``log(exp(xi) exp(s z))``;
* ``so3xr3``: rotation on SO(3), translation flat, ``(log(exp(omega) exp(s z_w)), v + s z_v)``, which
  is how robosuite's OSC_POSE applies a delta (world-frame translation, rotation composed on SO(3)).

The flat rotation representations of the paper's baseline (``rotmat9``, ``rot6d``) are in
``flat_rotation.py``. Two readings of a state (the head picks one with its ``target``):

* delta (LIBERO actions): ``action_to_state`` / ``state_to_action``; for the twist geometries the state
  is ``(rot_scale a[3:6], a[0:3])`` exactly, as ``action_to_twist`` always was;
* pose (the target is a pose ``(R, p)``): ``pose_to_state`` / ``state_to_pose``; ``euclidean`` and
  ``so3xr3`` use ``(rotvec(R), p)`` with ``|rotvec| <= pi``, ``lie`` uses ``log_SE3(R, p)`` (translation
  coordinate ``J_l(omega)^-1 p``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import torch

from . import _fused_se3 as FQ
from . import _kernels as K
from ._checks import check_same_dtype, check_tensor
from ._fused_step import FusedSamplerStep
from .so3 import _angle_from_sin_cos, so3_exp, so3_log


def expand_sigma(sigma: float | torch.Tensor, xi: torch.Tensor, fn: str = "expand_sigma") -> torch.Tensor:
    """Noise level(s) as a tensor that broadcasts against ``xi`` (..., 6).

    ``sigma`` is a number or a tensor whose shape is a prefix of ``xi.shape[:-1]`` (sizes may be 1),
    e.g. (B,) for xi (B, H, 6); it is right-padded with singleton dims and cast to xi's dtype.
    """
    if not isinstance(sigma, torch.Tensor):
        return torch.as_tensor(float(sigma), dtype=xi.dtype, device=xi.device)
    batch = tuple(xi.shape[:-1])
    shape = tuple(sigma.shape)
    if len(shape) > len(batch) or any(s not in (1, b) for s, b in zip(shape, batch)):
        raise ValueError(
            f"{fn}: sigma must be a number or a tensor whose shape is a prefix of xi.shape[:-1] = {batch} "
            f"(sizes may be 1), got sigma.shape = {shape}"
        )
    sigma = sigma.to(dtype=xi.dtype, device=xi.device)
    return sigma.reshape(shape + (1,) * (xi.dim() - len(shape)))


def _exp(xi: torch.Tensor) -> tuple[list[torch.Tensor], tuple]:
    c = K.components(xi, 6)
    return K.se3_exp(tuple(c[:3]), tuple(c[3:]))


class ActionGeometry(ABC):
    """Noising map, clean estimate, distance, and the action / pose <-> state conversions of one geometry."""

    name: str = ""
    is_lie_group: bool = False
    twist_dim: int = 6
    state_dim: int = 6
    translation: slice = slice(3, 6)  # where a state keeps its translation coordinates

    def __init__(self, rot_scale: float = 0.5) -> None:
        if not rot_scale > 0:
            raise ValueError(f"{type(self).__name__}: rot_scale must be > 0 (radians per action unit), got {rot_scale}")
        self.rot_scale = float(rot_scale)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(rot_scale={self.rot_scale})"

    # ------------------------------------------------------------------ noising
    @abstractmethod
    def _move(self, x: torch.Tensor, step: torch.Tensor) -> torch.Tensor:
        """x 'plus' the (already scaled) step: x + step, or log(exp(x) exp(step))."""

    def _checked(self, fn: str, x: torch.Tensor, z: torch.Tensor, sigma, names: tuple[str, str] = ("x", "z")
                 ) -> tuple[torch.Tensor, torch.Tensor]:
        check_tensor(x, (self.state_dim,), names[0], fn)
        check_tensor(z, (self.state_dim,), names[1], fn)
        check_same_dtype(fn, **{names[0]: x, names[1]: z})
        return z, expand_sigma(sigma, x, fn)

    def perturb(self, x0: torch.Tensor, z: torch.Tensor, sigma: float | torch.Tensor) -> torch.Tensor:
        """Noised state x_t from clean x0, standard noise z (..., state_dim) and level sigma (right perturbation)."""
        z, s = self._checked(f"{self.name}.perturb", x0, z, sigma, ("x0", "z"))
        return self._move(x0, s * z)

    def clean_estimate(self, x_t: torch.Tensor, z_hat: torch.Tensor, sigma: float | torch.Tensor) -> torch.Tensor:
        """Clean state implied by predicted noise z_hat: the perturbation run backwards."""
        z_hat, s = self._checked(f"{self.name}.clean_estimate", x_t, z_hat, sigma, ("x_t", "z_hat"))
        return self._move(x_t, -(s * z_hat))

    def relative(self, x_from: torch.Tensor, x_to: torch.Tensor) -> torch.Tensor:
        """The step ``d`` with ``x_to = _move(x_from, d)`` (broadcasting): ``log(exp(x_from)^-1 exp(x_to))`` for the
        twist geometries (``exp(-x) = exp(x)^-1``), ``x_to - x_from`` for the flat ones -- the geometry's own
        tangent coordinates of ``x_to`` at ``x_from`` (``s z`` when ``x_to = perturb(x_from, z, s)``)."""
        x_from, x_to = torch.broadcast_tensors(-x_from, x_to)
        return self._move(x_from.contiguous(), x_to.contiguous())

    def mean(self, x: torch.Tensor, iters: int = 20) -> torch.Tensor:
        """The geometry's mean of states ``x (N, D)``: the arithmetic mean for the flat geometries, the Karcher
        (Frechet) mean in the geometry's own tangent coordinates for the twist ones (fixed-point iteration
        ``m <- _move(m, mean_j relative(m, x_j))`` from the first state), so it does not depend on where the
        principal log cuts."""
        m = x.mean(0) if not self.is_lie_group else x[0]
        if not self.is_lie_group:
            return m
        for _ in range(iters):
            m = self._move(m, self.relative(m, x).mean(0))
        return m

    # ------------------------------------------------------------------ distance
    def distance(self, a: torch.Tensor, b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(rotation angle of R_a^T R_b in [0, pi], |p_a - p_b|) between the poses exp(twist(a)), exp(twist(b)).

        Defined identically for every geometry, on purpose: metrics must compare heads on equal terms,
        so a Euclidean head's twists are scored by the same group distance as a Lie head's (states of
        the flat rotation geometries are projected and read as delta twists first).
        """
        fn = f"{self.name}.distance"
        check_tensor(a, (self.state_dim,), "a", fn)
        check_tensor(b, (self.state_dim,), "b", fn)
        check_same_dtype(fn, a=a, b=b)
        Ra, pa = _exp(self.state_to_twist(a))
        Rb, pb = _exp(self.state_to_twist(b))
        # M = Ra^T Rb: only its trace and antisymmetric part are needed, entry by entry.
        m = [sum(Ra[3 * k + i] * Rb[3 * k + j] for k in range(3)) for i in range(3) for j in range(3)]
        s = 0.5 * K.stack_last([m[7] - m[5], m[2] - m[6], m[3] - m[1]])
        cos = 0.5 * (m[0] + m[4] + m[8] - 1.0)
        dp = K.stack_last([x - y for x, y in zip(pa, pb)])
        return _angle_from_sin_cos(s, cos), torch.linalg.vector_norm(dp, dim=-1)

    # ------------------------------------------------------------------ delta semantics (LIBERO actions)
    def action_to_twist(self, action: torch.Tensor) -> torch.Tensor:
        """LIBERO action (..., 6 or 7) -> twist (..., 6): omega = rot_scale * a[3:6], v = a[0:3]."""
        if not isinstance(action, torch.Tensor) or action.dim() == 0 or action.shape[-1] not in (6, 7):
            shape = tuple(action.shape) if isinstance(action, torch.Tensor) else type(action).__name__
            raise ValueError(f"{self.name}.action_to_twist: action must have shape (..., 6) or (..., 7), got {shape}")
        return torch.cat([self.rot_scale * action[..., 3:6], action[..., 0:3]], dim=-1)

    def twist_to_action(self, xi: torch.Tensor) -> torch.Tensor:
        """Twist (..., 6) -> the 6 pose dims of a LIBERO action (no gripper)."""
        check_tensor(xi, (6,), "xi", f"{self.name}.twist_to_action")
        return torch.cat([xi[..., 3:6], xi[..., 0:3] / self.rot_scale], dim=-1)

    def twist_to_state(self, xi: torch.Tensor) -> torch.Tensor:
        """Delta twist (omega, v) (..., 6) -> state; the identity for the twist geometries."""
        return check_tensor(xi, (6,), "xi", f"{self.name}.twist_to_state")

    def state_to_twist(self, x: torch.Tensor) -> torch.Tensor:
        """State -> delta twist (omega, v) (..., 6) (projecting first where the state is a flat rotation)."""
        return check_tensor(x, (self.state_dim,), "x", f"{self.name}.state_to_twist")

    def action_to_state(self, action: torch.Tensor) -> torch.Tensor:
        """LIBERO action (..., 6 or 7) -> state (..., state_dim); for the twist geometries = action_to_twist."""
        return self.twist_to_state(self.action_to_twist(action))

    def state_to_action(self, x: torch.Tensor) -> torch.Tensor:
        """State (..., state_dim) -> the 6 pose dims of a LIBERO action (no gripper, no clipping)."""
        check_tensor(x, (self.state_dim,), "x", f"{self.name}.state_to_action")
        return self.twist_to_action(self.state_to_twist(x))

    # ------------------------------------------------------------------ pose semantics
    def pose_to_state(self, R: torch.Tensor, p: torch.Tensor, validate: bool = True) -> torch.Tensor:
        """Pose (R (..., 3, 3), p (..., 3)) -> state (..., state_dim); ``validate`` checks R is a rotation."""
        fn = f"{self.name}.pose_to_state"
        check_tensor(R, (3, 3), "R", fn)
        check_tensor(p, (3,), "p", fn)
        check_same_dtype(fn, R=R, p=p)
        if tuple(R.shape[:-2]) != tuple(p.shape[:-1]):
            raise ValueError(f"{fn}: R (..., 3, 3) and p (..., 3) need the same leading shape, got "
                             f"{tuple(R.shape)} and {tuple(p.shape)}")
        if validate:
            check_rotation(R, "R", fn)
        return self._pose_to_state(R, p)

    def state_to_pose(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """State (..., state_dim) -> pose (R (..., 3, 3) a rotation, p (..., 3))."""
        check_tensor(x, (self.state_dim,), "x", f"{self.name}.state_to_pose")
        return self._state_to_pose(x)

    def pose_translation(self, x: torch.Tensor) -> torch.Tensor:
        """The position (..., 3) of the pose a state stands for under the *pose* reading: the executed
        position of a pose target (for ``lie`` the translation of ``exp(x)``, ``J_l(omega) v``; for every
        other geometry the stored translation coordinates)."""
        check_tensor(x, (self.state_dim,), "x", f"{self.name}.pose_translation")
        return self._pose_translation(x)

    @property
    def embedding_dim(self) -> int:
        """Width of :meth:`embed`: 12 for the group geometries, the state's own width for the flat ones."""
        return 12 if self.is_lie_group else self.state_dim

    def embed(self, x: torch.Tensor) -> torch.Tensor:
        """A continuous, one-to-one embedding of a (noisy) state: what a denoiser should see.

        The group geometries (``lie``, ``so3xr3``) store their noisy state in principal-log coordinates, which
        jump where the rotation angle crosses pi; their embedding is the group element itself, ``[vec R, p]``
        (12; ``p`` = :meth:`pose_translation`: for ``lie`` the translation of ``exp(x)``). A flat geometry's
        noisy state is a vector noised additively (``euclidean``'s axis-angle in R^3, ``rotmat9``'s raw matrix,
        ``rot6d``'s raw frame): it never wraps, so it is its own continuous embedding -- and ``exp`` of a flat
        axis-angle would not be one-to-one (``omega`` and ``omega + 2 pi u`` give one R), destroying what the
        noise added once it passes pi. So every denoiser sees its state as a continuous one-to-one function,
        the issue-20 fix for "geometry" being confounded with a discontinuous input.
        """
        check_tensor(x, (self.state_dim,), "x", f"{self.name}.embed")
        return self._embed(x)

    def _embed(self, x: torch.Tensor) -> torch.Tensor:
        if not self.is_lie_group:
            return x
        return torch.cat([self._raw_rotation(x).flatten(-2), self._pose_translation(x)], dim=-1)

    def _pose_translation(self, x: torch.Tensor) -> torch.Tensor:
        return x[..., self.translation]

    def raw_rotation(self, x: torch.Tensor) -> torch.Tensor:
        """The rotation part (..., 3, 3) of a state BEFORE any projection (exp(omega) for the twist geometries)."""
        check_tensor(x, (self.state_dim,), "x", f"{self.name}.raw_rotation")
        return self._raw_rotation(x)

    def _pose_to_state(self, R: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
        return torch.cat([so3_log(R), p], dim=-1)

    def _state_to_pose(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return so3_exp(x[..., 0:3]), x[..., 3:6]

    def _raw_rotation(self, x: torch.Tensor) -> torch.Tensor:
        return so3_exp(x[..., 0:3])


def check_rotation(R: torch.Tensor, name: str, fn: str, tol: float = 1e-3) -> None:
    """Raise unless every R is a rotation: |R^T R - I|_F <= tol and det R > 0."""
    eye = torch.eye(3, dtype=R.dtype, device=R.device)
    err = torch.linalg.matrix_norm(R.transpose(-1, -2) @ R - eye)
    det = torch.linalg.det(R)
    if R.numel() and not bool(((err <= tol) & (det > 0)).all()):
        raise ValueError(f"{fn}: {name} must hold rotation matrices (|R^T R - I| <= {tol}, det > 0); "
                         f"got max |R^T R - I| = {float(err.max()):.3g}, min det = {float(det.min()):.3g}")


class EuclideanGeometry(ActionGeometry):
    """Flat noising, xi_t = xi_0 + sigma z."""

    name = "euclidean"
    is_lie_group = False

    def _move(self, xi: torch.Tensor, step: torch.Tensor) -> torch.Tensor:
        return xi + step


class SE3Geometry(FusedSamplerStep, ActionGeometry):
    """Noising on SE(3) with a right (body-frame) perturbation, xi_t = log(exp(xi_0) exp(sigma z)).

    The log returns rotation angles in [0, pi], so a clean estimate inverts a perturbation exactly as
    long as the composed rotation stays below pi.
    """

    name = "lie"
    is_lie_group = True
    _group = (FQ.exp, FQ.compose, FQ.log)  # the fused sampler step's maps (_fused_step.py)

    def _move(self, xi: torch.Tensor, step: torch.Tensor) -> torch.Tensor:
        xi, step = torch.broadcast_tensors(xi, step)
        w, v = K.se3_log(*K.compose(*_exp(xi), *_exp(step)))
        return K.stack_last([*w, *v])

    def _pose_to_state(self, R: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
        w, v = K.se3_log(K.matrix_components(R, 3, 3), tuple(K.components(p, 3)))
        return K.stack_last([*w, *v])

    def _state_to_pose(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        R, p = _exp(x)
        return K.stack_last(R).unflatten(-1, (3, 3)), K.stack_last(list(p))

    def _pose_translation(self, x: torch.Tensor) -> torch.Tensor:
        return K.stack_last(list(_exp(x)[1]))

    def _embed(self, x: torch.Tensor) -> torch.Tensor:
        R, p = _exp(x)  # one exp for both parts
        return K.stack_last([*R, *p])


class SO3xR3Geometry(FusedSamplerStep, ActionGeometry):
    """Rotation noised on SO(3) (right perturbation), translation flat: OSC_POSE's delta semantics.

    ``omega_t = log(exp(omega) exp(s z_w))`` (composed as unit quaternions, log angle in [0, pi]) and
    ``v_t = v + s z_v``; no rotation-translation coupling, unlike SE(3).
    """

    name = "so3xr3"
    is_lie_group = True
    _group = (FQ.so3r3_exp, FQ.so3r3_compose, FQ.so3r3_log)

    def _move(self, x: torch.Tensor, step: torch.Tensor) -> torch.Tensor:
        x, step = torch.broadcast_tensors(x, step)
        c, d = K.components(x, 6), K.components(step, 6)
        q = K.quaternion_multiply(K.quaternion_from_rotvec(*c[:3]), K.quaternion_from_rotvec(*d[:3]))
        w = K.quaternion_log(q)[0]
        return K.stack_last([*w, c[3] + d[3], c[4] + d[4], c[5] + d[5]])
