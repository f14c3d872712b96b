"""Seventh pilot: the flat-rotation heads' noise off SO(3) computed from the state, the network left a residual.

python results/study_adaln/pilots/pilot_normal_skip.py <config> <task> <head> <seed> [key=value ...]

``rotmat9`` (9 numbers) and ``rot6d`` (6) noise a rotation in 6 / 3 directions that leave the manifold of valid
rotations (frames). Under the VE schedule ``x_t = x_0 + s z``; with ``Y`` the nearest orthonormal frame to the noisy
rotation block ``M_t`` (polar factor, ``U V^T`` of its SVD), ``M_t - Y`` lies in the normal space at ``Y``
(``{Y S : S symmetric}``), and for small ``s`` it is ``s`` times the normal part of ``z`` (measured: with a perfect
tangent prediction the computed noise is within 0.6% / 6% / 35% of ``z`` at s = 0.02 / 0.2 / 0.6 for rotmat9, the
rest curvature). Here the denoiser's prediction is ``z_hat = P_N(M_t - Y) / s + out`` for the rotation block
(``P_N(A) = Y sym(Y^T A)``) and ``out`` for the translation: a skip in the off-manifold directions only, so that at
the small levels, where the flat heads lose their precision, the network's target there is a small residual and
what it must learn is the tangent part, the 6 directions every other geometry's network predicts; it can still
represent any ``z_hat`` (the curvature, the shrunk posterior mean at high noise). Training (the loss sees this
``z_hat``; no gradient through the computed part) and sampling (``sample_states`` calls the same ``denoise``) both
use it. 6-D states have no normal directions: for them the pilot is the study's head, unchanged. Pilot-local: no
study setting changes.
"""
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from pilot import main  # noqa: E402  (the pilots' one train-and-measure routine)
from vla_lie_head.heads.projected_estimates import has_off_manifold_directions  # noqa: E402
from vla_lie_head.heads.score import ScoreMatchingHead  # noqa: E402


def rotation_block(name: str, x: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) for rotmat9 (row-major), (..., 3, 2) for rot6d (the two stored columns)."""
    if name == "rotmat9":
        return x[..., 0:9].unflatten(-1, (3, 3))
    return torch.stack([x[..., 0:3], x[..., 3:6]], dim=-1)


def flatten_block(name: str, m: torch.Tensor) -> torch.Tensor:
    return m.flatten(-2) if name == "rotmat9" else torch.cat([m[..., 0], m[..., 1]], dim=-1)


def normal_part(y: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
    """``Y sym(Y^T A)``: the component of ``A`` normal to the orthonormal frames at ``Y`` (Frobenius metric)."""
    s = y.transpose(-1, -2) @ a
    return y @ (0.5 * (s + s.transpose(-1, -2)))


def normal_skip_noise(name: str, x_t: torch.Tensor, out: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
    """``z_hat``: the computed normal noise of the rotation block plus the network's output (a residual)."""
    m = rotation_block(name, x_t)
    with torch.no_grad():
        u, _, vh = torch.linalg.svd(m, full_matrices=False)
        y = u @ vh
        computed = normal_part(y, m - y) / s[..., None]
    n = flatten_block(name, computed)
    return torch.cat([n + out[..., :n.shape[-1]], out[..., n.shape[-1]:]], dim=-1)


_study_denoise = ScoreMatchingHead.denoise


def denoise_with_normal_skip(self, cond, x_t, t):  # noqa: ANN001, ANN201
    out = _study_denoise(self, cond, x_t, t)
    if not has_off_manifold_directions(self.geometry):
        return out
    if self.cfg.precondition or self.cfg.sigma_in_data_std or self.cfg.schedule != "ve":
        raise ValueError("pilot_normal_skip: written for the study's VE heads without a skip or per-dim sigma")
    _, s, _ = self._levels(t)
    return normal_skip_noise(self.geometry.name, x_t.float(), out, s)


ScoreMatchingHead.denoise = denoise_with_normal_skip

if __name__ == "__main__":
    main(sys.argv[1:], label="normal-skip")
