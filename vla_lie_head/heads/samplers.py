"""Samplers of the score heads: pure functions, one code path for every geometry and schedule.

Both samplers walk the K levels ``t_0 = 1 > t_1 > ... > t_{K-1} = 1/K`` (:func:`inference_times`) and
differ only in the noise of the re-noising step (DDIM with ``eta = 0`` or ``eta = 1``):

1. start from the prior at ``t_0`` (below);
2. at each level: ``z_hat = denoise(x, t_k)``; clean estimate ``x0_hat = clean_estimate(x, z_hat, s) / a``;
3. re-noise to the next level through the geometry's own map, ``x = perturb(a' x0_hat, n, s')``, with
   unit-variance noise ``n = sqrt(1 - c^2) z_hat + c eps``, ``eps`` fresh, ``c = eta sqrt(1 - r^2)`` and
   ``r = sigma' / sigma`` the ratio of the VE-equivalent levels ``sigma = s / a``:
   * ``deterministic`` (``eta = 0``, DDIM): ``n = z_hat`` (the predicted noise is reused);
   * ``stochastic`` (``eta = 1``, ancestral): in the Euclidean geometry this is exactly the Gaussian
     posterior ``q(x_{t'} | x_t, x0 = x0_hat)`` of the forward process, i.e. DDPM's reverse step
     ``x_{t'} / a' = x0_hat + (sigma'^2 / sigma) z_hat + sigma' sqrt(1 - r^2) eps``; for the group
     geometries it is the same step in the tangent space at ``x0_hat`` (right perturbation), which
     reduces to the Euclidean one as the noise goes to zero. (The sampler this replaces re-noised with
     fresh noise at the full next level, ``n = eps``, which is not a reverse process: with the exact
     denoiser on N(0, 0.15^2) data it returns a std of ~0.105.)
4. the result is the last clean estimate (for ``lie`` the log of a group element, no projection; for
   the flat rotation geometries the head projects it).

Steps 2-3 are one call, ``step(...)``: :func:`reference_step` (``clean_estimate`` then ``perturb``) for every
geometry, or the geometry's own fused ``sampler_step`` where it has one (``lie``: the group element is
carried between steps and the clean estimate and the re-noise share the composed element; tested equal
to the reference path).

The prior at t = 1 (the honest part). A sampler must start from the marginal of the forward process at
``t_0``, ``perturb(a_1 x0, z, s_1)`` with ``x0`` from the data; the standard prior ``perturb(0, eps, s_1)``
(``prior_mean = prior_std = None``, the default, as before) ignores the data's mean and spread, which at
``s_1 = 1`` biases the result (e.g. the weights of a two-mode mixture whose mean is not 0, or a keypose
near a half turn). With ``prior_mean``, ``prior_std`` (state units; the head passes its state statistics)
the start is the Gaussian with the marginal's first two moments,
``perturb(a_1 mean, sqrt(1 + a_1^2 std^2 / s_1^2) eps, s_1)``; what remains is the marginal's non-Gaussian
part, of relative size ``(a_1 std / s_1)^4`` -- small when ``s_1 / a_1`` is a few data stds, which is what
the exact-answer tests check and the head's default levels give (``sigma_max = 1`` vs stds <= 0.5).

With an oracle denoiser that returns the true noise, both samplers return ``x0`` exactly.

Noise comes from ``generator``: ``None`` (torch's global generator), one ``torch.Generator``, or a list of
B generators (sample b's noise from generator b only, so a batched call equals the unbatched calls).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from typing import Any

import torch

from vla_lie_head.heads.schedules import NoiseSchedule, VESchedule, _pad, forward_noise, inference_times

FUSED = True  # default of sample(fused=None): the geometries' fused steps; False: the reference path everywhere
Denoiser = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]  # (x_t (B,H,D), t (B,)) -> z_hat (B,H,D)
Generators = torch.Generator | Sequence[torch.Generator] | None


def draw_noise(
    shape: Sequence[int],
    generator: Generators,
    *,
    device: torch.device | str | None = None,
    dtype: torch.dtype = torch.float32,
) -> torch.Tensor:
    """Standard normal noise of ``shape`` (B, ...); with a list of B generators, row b from generator b."""
    shape = tuple(int(n) for n in shape)
    if generator is None:
        return torch.randn(shape, device=device, dtype=dtype)
    if isinstance(generator, torch.Generator):
        return torch.randn(shape, generator=generator, device=generator.device, dtype=dtype).to(device)
    generators = list(generator)
    if len(generators) != shape[0]:
        raise ValueError(f"draw_noise: got {len(generators)} generators for a batch of {shape[0]}; need one each")
    rows = [torch.randn(shape[1:], generator=g, device=g.device, dtype=dtype).to(device) for g in generators]
    return torch.stack(rows, dim=0)


def bank_centers(bank: torch.Tensor, batch: int, generator: Generators, device=None) -> torch.Tensor:
    """``batch`` clean states drawn uniformly from ``bank (N, ...)`` (row b from generator b with a list)."""
    n = bank.shape[0]
    if generator is None or isinstance(generator, torch.Generator):
        gen_device = generator.device if isinstance(generator, torch.Generator) else None
        idx = torch.randint(n, (batch,), generator=generator, device=gen_device)
    else:
        generators = list(generator)
        if len(generators) != batch:
            raise ValueError(f"bank_centers: got {len(generators)} generators for a batch of {batch}; need one each")
        idx = torch.cat([torch.randint(n, (1,), generator=g, device=g.device) for g in generators])
    return bank.to(device)[idx.to(bank.device if device is None else device)]


def prior_parts(schedule: NoiseSchedule, eps: torch.Tensor, t0: torch.Tensor, prior_mean: torch.Tensor | None = None,
                prior_std: torch.Tensor | None = None, prior_centers: torch.Tensor | None = None
                ) -> tuple[torch.Tensor | None, torch.Tensor, torch.Tensor]:
    """(center or None, noise, s (B,)) of the prior draw ``perturb(center, noise, s)`` at level ``t0 (B,)``.

    ``prior_centers`` (B, ...): clean states drawn from the training targets (:func:`bank_centers`), so the
    draw ``perturb(a_1 x0, eps, s_1)`` is exactly the forward process's (unconditional) t = 1 marginal in
    the geometry's own noising map -- no Gaussian approximation of it.
    """
    a1, s1 = schedule.coefficients(t0.to(eps.dtype))
    if prior_centers is not None:
        if prior_mean is not None or prior_std is not None:
            raise ValueError("sampler: give prior_bank or prior_mean/prior_std, not both")
        return _pad(a1, eps) * prior_centers.to(eps), eps, s1
    if prior_mean is None and prior_std is None:
        return None, eps, s1
    if prior_mean is None or prior_std is None:
        raise ValueError("sampler: give both prior_mean and prior_std, or neither")
    a, s = _pad(a1, eps), _pad(s1, eps)
    mean, std = prior_mean.to(eps), prior_std.to(eps)
    return (a * mean).expand_as(eps), torch.sqrt(1.0 + (a * std / s) ** 2) * eps, s1


def prior_draw(geometry: Any, schedule: NoiseSchedule, eps: torch.Tensor, t0: torch.Tensor,
               prior_mean: torch.Tensor | None = None, prior_std: torch.Tensor | None = None,
               prior_centers: torch.Tensor | None = None) -> torch.Tensor:
    """The sampler's start at level ``t0 (B,)`` from standard noise ``eps`` (see the module docstring)."""
    center, noise, s1 = prior_parts(schedule, eps, t0, prior_mean, prior_std, prior_centers)
    if center is None:
        return forward_noise(geometry, schedule, torch.zeros_like(eps), eps, t0)
    return geometry.perturb(center, noise, s1)


def renoise_weights(schedule: NoiseSchedule, t: torch.Tensor, t_next: torch.Tensor, eta: float
                    ) -> tuple[torch.Tensor, torch.Tensor]:
    """(weight of z_hat, weight of fresh noise) of the unit-variance re-noising noise, per sample (B,)."""
    a, s = schedule.coefficients(t)
    a2, s2 = schedule.coefficients(t_next)
    r = (s2 / a2) / (s / a)
    c = eta * torch.sqrt((1.0 - r * r).clamp_min(0.0))
    return torch.sqrt(1.0 - c * c), c


def sample(
    geometry: Any,
    schedule: NoiseSchedule,
    denoise: Denoiser,
    shape: Sequence[int],
    *,
    num_steps: int,
    eta: float = 0.0,
    stochastic: bool | None = None,
    generator: Generators = None,
    device: torch.device | str | None = None,
    dtype: torch.dtype = torch.float32,
    xi_init: torch.Tensor | None = None,
    prior_mean: torch.Tensor | None = None,
    prior_std: torch.Tensor | None = None,
    prior_bank: torch.Tensor | None = None,
    return_trajectory: bool = False,
    fused: bool | None = None,
) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """Run the sampler; returns ``(x0_hat (B, H, D), trajectory)``, trajectory = K clean estimates or [].

    ``eta`` in [0, 1] (``stochastic=True`` means ``eta = 1``). ``xi_init`` replaces the prior draw (a
    chunk already noised to level ``t_0 = 1``), which is what the exact-answer tests use. The group maths
    run in ``dtype`` (float32 by default; with ``xi_init``, its dtype), whatever the network's dtype.
    ``fused`` uses the geometry's own ``sampler_step`` where it has one (``lie``, ``so3xr3``); ``False``
    forces the reference path (:func:`reference_step`), which the fused one is tested against; ``None``
    (default) reads the module switch ``FUSED`` (True; benchmarks flip it to time the reference path).
    ``prior_bank (N, H, D)``: clean training states; the start is then the exact t = 1 marginal
    ``perturb(a_1 x0, eps, s_1)`` with ``x0`` drawn from the bank (after ``eps``, from the same generator).
    """
    if num_steps < 1:
        raise ValueError(f"sampler: num_steps must be >= 1, got {num_steps}")
    eta = 1.0 if stochastic else (0.0 if stochastic is False else float(eta))
    if not 0.0 <= eta <= 1.0 or math.isnan(eta):
        raise ValueError(f"sampler: eta must be in [0, 1], got {eta}")
    shape = tuple(int(n) for n in shape)
    batch = shape[0]
    times = inference_times(num_steps, device=device)
    use_fused = (FUSED if fused is None else fused) and hasattr(geometry, "sampler_step")
    if xi_init is not None:
        if tuple(xi_init.shape) != shape:
            raise ValueError(f"sampler: xi_init has shape {tuple(xi_init.shape)}, expected {shape}")
        x = xi_init
        elem = geometry.sampler_begin(x) if use_fused else x  # what the steps carry (a group element for lie)
    else:
        eps = draw_noise(shape, generator, device=device, dtype=dtype)
        t0 = times[:1].expand(batch).to(dtype)
        centers = None if prior_bank is None else bank_centers(prior_bank, batch, generator, device=eps.device)
        if use_fused:
            elem = geometry.sampler_start(*prior_parts(schedule, eps, t0, prior_mean, prior_std, centers))
            x = geometry.sampler_read(elem)
        else:
            x = elem = prior_draw(geometry, schedule, eps, t0, prior_mean, prior_std, centers)
    step = geometry.sampler_step if use_fused else functools.partial(reference_step, geometry)
    unit_a = isinstance(schedule, VESchedule)  # a_t = 1: no scaling at all (bit for bit as before)
    trajectory: list[torch.Tensor] = []
    x0_hat = x
    t_next = times[:1].expand(batch).to(x.dtype)
    a_next, s_next = schedule.coefficients(t_next)
    for k in range(num_steps):
        t, a, s = t_next, a_next, s_next  # this level's coefficients, computed once per level
        x_k = x if k == 0 or not use_fused else geometry.sampler_read(elem)
        z_hat = denoise(x_k, t).to(x.dtype)
        last = k + 1 == num_steps
        s_next = a_next = noise = None
        if not last:
            t_next = times[k + 1].expand(batch).to(x.dtype)
            a_next, s_next = schedule.coefficients(t_next)
            if eta > 0:
                w_pred, w_fresh = renoise_weights(schedule, t, t_next, eta)
                fresh = draw_noise(shape, generator, device=x.device, dtype=x.dtype)
                noise = _pad(w_pred, z_hat) * z_hat + _pad(w_fresh, z_hat) * fresh
        elem, clean = step(elem, z_hat, s, s_next, noise, None if unit_a else a, None if unit_a else a_next,
                           want_clean=return_trajectory or last)
        if clean is not None:
            x0_hat = clean
            if return_trajectory:
                trajectory.append(clean)
        if not use_fused and elem is not None:
            x = elem
    return x0_hat, trajectory


def reference_step(
    geometry: Any, x: torch.Tensor, z_hat: torch.Tensor, s: torch.Tensor, s_next: torch.Tensor | None = None,
    noise: torch.Tensor | None = None, a: torch.Tensor | None = None, a_next: torch.Tensor | None = None,
    want_clean: bool = True,
) -> tuple[torch.Tensor | None, torch.Tensor]:
    """One sampler step through ``clean_estimate`` and ``perturb`` (every geometry; the fused steps'
    reference): ``x0_hat = clean_estimate(x, z_hat, s) / a``, ``x_next = perturb(a' x0_hat, noise, s')``.
    ``a = a_next = None``: a = 1 (VE); ``noise = None``: reuse z_hat (DDIM eta = 0)."""
    x0_hat = geometry.clean_estimate(x, z_hat, s)
    if a is not None:
        x0_hat = x0_hat / _pad(a, x)
    if s_next is None:
        return None, x0_hat
    y = x0_hat if a_next is None else _pad(a_next, x) * x0_hat
    return geometry.perturb(y, z_hat if noise is None else noise, s_next), x0_hat


def sample_deterministic(geometry: Any, schedule: NoiseSchedule, denoise: Denoiser, shape, **kw):
    """DDIM (eta = 0): re-noise each clean estimate with the *predicted* noise (noise only at the start)."""
    return sample(geometry, schedule, denoise, shape, eta=0.0, **kw)


def sample_stochastic(geometry: Any, schedule: NoiseSchedule, denoise: Denoiser, shape, **kw):
    """Ancestral (DDIM eta = 1): the forward process's posterior step, through the geometry's map."""
    return sample(geometry, schedule, denoise, shape, eta=1.0, **kw)


SAMPLERS: dict[str, Callable[..., tuple[torch.Tensor, list[torch.Tensor]]]] = {
    "deterministic": sample_deterministic,
    "stochastic": sample_stochastic,
}
