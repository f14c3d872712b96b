"""Train the training seeds of one task x head together, each member drawing exactly what its solo run draws.

Why: a study run is a small network on small batches, so a solo run pays per-op and per-call overhead
(Python, autograd, optimizer, numpy/scipy calls) on every step. The members of an ensemble share that
overhead where it can be shared and keep everything else their own:

* each member is built as :func:`.train.train_run` builds it (``torch.manual_seed(seed)``, pool and
  statistics from ``np.random.default_rng(seed)``); the torch RNG state right after the policy's
  initialisation goes into the member's own ``torch.Generator``, from which it draws ``t`` then ``z``
  each step (:meth:`draw_training_noise`) -- the solo run's global-RNG stream, value for value;
* each member's batch (indices, true chunks) comes from its own numpy generator in the solo order;
* each member has its own gradient clipping and Adam state (AdamW is elementwise, so one optimizer over
  all members' tensors is the same maths per member);
* validation and evaluation run per member through the solo code (:func:`.train.validate`).

Two ways to compute the members' losses, picked per task x head by measurement (:func:`pick_mode`):
``loop`` -- each member's own forward, one backward of the sum (bit-identical to the solo runs: separate
graphs, the sum's gradient is 1 for each); ``vmap`` -- the members' parameters stacked
(``torch.func.stack_module_state``) and one ``vmap(functional_call)`` forward/backward, which pays for
every score head (fewer, larger kernels; most on keypose's one-step chunks) and changes float32 rounding
(batched kernels, the math attention kernel), so members then match their solo runs to float32 tolerance, not bitwise
(tests/study/test_study_ensemble.py: parameters to 1e-3 after 12 steps, the curve to 1e-4).
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.func import functional_call, stack_module_state, vmap
from torch.nn.attention import SDPBackend, sdpa_kernel

from .model import StatePolicy
from .task_base import Scenes, StudyTask
from .train import TrainConfig, _lr_factor, validate, validation_set

VMAP_MAX_TOKENS = 512  # above this many tokens (batch x chunk size) per member the l1 head loops (pick_mode)


@dataclass
class Member:
    """One training seed: its policy, its generators and its curve."""

    seed: int
    policy: StatePolicy
    rng: np.random.Generator
    pool: Scenes
    noise: torch.Generator
    curve: list[dict[str, float]] = field(default_factory=list)


def build_member(task: StudyTask, head: str, seed: int, cfg: TrainConfig, settings: dict[str, Any]) -> Member:
    """``train_run``'s prologue for ``seed``, with the torch RNG after initialisation captured."""
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    pool = task.draw_scenes(cfg.pool_scenes, rng)
    stats_actions = task.sample_truth(pool, 1, rng)[:, 0]
    policy = StatePolicy(task, head, pool.obs, stats_actions, cfg.encoder, settings)
    noise = torch.Generator()
    noise.set_state(torch.get_rng_state())
    return Member(seed, policy, rng, pool, noise)


class _Loss(nn.Module):
    """``policy`` -> its training loss, as a module (what ``functional_call`` needs)."""

    def __init__(self, policy: StatePolicy) -> None:
        super().__init__()
        self.policy = policy

    def forward(self, obs: torch.Tensor, actions: torch.Tensor, *noise: torch.Tensor) -> torch.Tensor:
        head = self.policy.head
        return head.loss_terms(self.policy.encoder(obs), actions, *noise)["loss"]


def _concat(scenes: list[Scenes]) -> Scenes:
    return Scenes(np.concatenate([s.obs for s in scenes]),
                  {k: np.concatenate([s.params[k] for s in scenes]) for k in scenes[0].params})


def draw_truths(task: StudyTask, subs: list[Scenes], rngs: list[np.random.Generator]) -> list[np.ndarray]:
    """``task.sample_truth(sub, 1, rng)`` for each member, bit for bit: each member's random draws from its
    own generator, the deterministic part (rotations, screws: numpy/scipy calls whose cost is mostly per
    call) once on all members' rows, where the task splits the two (``truth_draws`` / ``truth_from_draws``)."""
    if not hasattr(task, "truth_draws"):
        return [task.sample_truth(sub, 1, rng) for sub, rng in zip(subs, rngs)]
    draws = [task.truth_draws(sub, 1, rng) for sub, rng in zip(subs, rngs)]
    joint = task.truth_from_draws(_concat(subs), {k: np.concatenate([d[k] for d in draws]) for k in draws[0]})
    return np.split(joint, np.cumsum([len(s) for s in subs])[:-1])


def _draw_batches(task: StudyTask, members: list[Member], batch_size: int) -> list[tuple]:
    """Each member's step draws in its solo order: indices and true chunks (numpy), then t, z (torch)."""
    subs = [m.pool.subset(m.rng.integers(0, len(m.pool), batch_size)) for m in members]
    truths = draw_truths(task, subs, [m.rng for m in members])
    out = []
    for m, sub, truth in zip(members, subs, truths):
        actions = torch.as_tensor(truth[:, 0].astype(np.float32))
        draw = getattr(m.policy.head, "draw_training_noise", None)
        noise = tuple(draw(actions, m.noise)) if draw is not None else ()
        out.append((torch.as_tensor(sub.obs), actions, noise))
    return out


def _clip_stacked(grads: list[torch.Tensor], max_norm: float) -> None:
    """``clip_grad_norm_`` per member of stacked gradients ``(E, ...)``."""
    e = grads[0].shape[0]
    norms = torch.stack([torch.linalg.vector_norm(g.reshape(e, -1), 2, dim=1) for g in grads], 1)
    coef = torch.clamp(max_norm / (torch.linalg.vector_norm(norms, 2, dim=1) + 1e-6), max=1.0)
    for g in grads:
        g.mul_(coef.view(e, *([1] * (g.dim() - 1))))


class _LoopStep:
    """Each member's own forward, one backward of the sum, per-member clipping."""

    def __init__(self, members: list[Member], cfg: TrainConfig, foreach: bool) -> None:
        self.members = members
        params = [p for m in members for p in m.policy.parameters()]
        self.opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay, foreach=foreach)

    def __call__(self, batches: list[tuple], lr: float, cfg: TrainConfig) -> torch.Tensor:
        for g in self.opt.param_groups:
            g["lr"] = lr
        losses = [m.policy.head.loss_terms(m.policy.encoder(obs), act, *noise)["loss"]
                  for m, (obs, act, noise) in zip(self.members, batches)]
        self.opt.zero_grad(set_to_none=True)
        torch.stack(losses).sum().backward()
        for m in self.members:
            torch.nn.utils.clip_grad_norm_(m.policy.parameters(), cfg.grad_clip)
        self.opt.step()
        return torch.stack([loss.detach() for loss in losses])

    def sync(self) -> None:
        """Nothing to do: the members' modules are trained in place."""


class _VmapStep:
    """The members' parameters stacked; one ``vmap(functional_call)`` forward and backward."""

    def __init__(self, members: list[Member], cfg: TrainConfig, foreach: bool) -> None:
        self.members = members
        self.params, self.buffers = stack_module_state([_Loss(m.policy) for m in members])
        self.names = list(self.params)
        self.base = copy.deepcopy(_Loss(members[0].policy)).to("meta")
        self.opt = torch.optim.AdamW(list(self.params.values()), lr=cfg.lr, weight_decay=cfg.weight_decay,
                                     foreach=foreach)
        self._loss = vmap(lambda p, b, obs, act, *noise: functional_call(self.base, (p, b), (obs, act, *noise)))

    def __call__(self, batches: list[tuple], lr: float, cfg: TrainConfig) -> torch.Tensor:
        for g in self.opt.param_groups:
            g["lr"] = lr
        obs = torch.stack([b[0] for b in batches])
        act = torch.stack([b[1] for b in batches])
        noise = tuple(torch.stack(parts) for parts in zip(*[b[2] for b in batches]))
        with sdpa_kernel(SDPBackend.MATH):  # the fused CPU attention kernel has no batching rule
            losses = self._loss(self.params, self.buffers, obs, act, *noise)
        self.opt.zero_grad(set_to_none=True)
        losses.sum().backward()
        _clip_stacked([p.grad for p in self.params.values()], cfg.grad_clip)
        self.opt.step()
        return losses.detach()

    @torch.no_grad()
    def sync(self) -> None:
        """Copy the stacked parameters into the members' modules (before validating or returning them)."""
        for i, m in enumerate(self.members):
            own = dict(_Loss(m.policy).named_parameters())
            for name in self.names:
                own[name].copy_(self.params[name][i])


def pick_mode(task: StudyTask, head: str, cfg: TrainConfig) -> str:
    """``vmap`` except for the l1 head on long chunks, where it was measured to lose (its small MLP is
    matmul-bound there: 8.4-8.9 ms per member-step looped vs 8.9-9.8 vmapped on chunk and delta); every
    score head gains from vmap (ms per member-step, loop -> vmap, 5 seeds, 2 shared cores, load 3-5: chunk
    lie 30-34 -> 24-26, chunk rotmat9 26-27 -> 23-25, delta lie 32 -> 23-25), as does keypose l1 (3.6-3.8
    -> 2.7)."""
    if head == "l1" and task.chunk_size * cfg.batch_size > VMAP_MAX_TOKENS:
        return "loop"
    return "vmap"


def train_ensemble(task: StudyTask, head: str, seeds: list[int], cfg: TrainConfig, head_settings: dict[str, Any],
                   mode: str | None = None, foreach: bool = True,
                   timings: dict[str, float] | None = None) -> list[Member]:
    """``train_run(task, head, s, cfg, head_settings)`` for every ``s`` in ``seeds``, trained together.

    Returns the members in seed order: ``policy`` and ``curve`` as ``train_run`` returns them, ``noise``
    holding the torch RNG state the solo run leaves behind (:func:`use_member_rng`); ``mode`` ``loop`` |
    ``vmap`` (None: :func:`pick_mode`); ``foreach``: the foreach AdamW kernels (the same update maths);
    ``timings``: CPU seconds per part (build, draws, step, validate) are added to it."""
    clock = _PartClock(timings)
    members = [build_member(task, head, s, cfg, head_settings) for s in seeds]
    mode = mode or pick_mode(task, head, cfg)
    step_fn = {"loop": _LoopStep, "vmap": _VmapStep}[mode](members, cfg, foreach)
    val = validation_set(task, cfg)
    clock.lap("build")
    t0, losses = time.perf_counter(), []
    for step in range(1, cfg.steps + 1):
        batches = _draw_batches(task, members, cfg.batch_size)
        clock.lap("draws")
        losses.append(step_fn(batches, cfg.lr * _lr_factor(step, cfg), cfg))
        clock.lap("step")
        if step % cfg.eval_every == 0 or step == cfg.steps:
            step_fn.sync()
            per_member = torch.stack(losses).T.tolist()  # the solo run's float(loss) per step
            for m, ls in zip(members, per_member):
                row = {"step": step, "train_loss": float(np.mean(ls)), "seconds": time.perf_counter() - t0}
                row.update(validate(m.policy, task, val, cfg))
                m.curve.append(row)
            losses = []
            clock.lap("validate")
    step_fn.sync()
    for m in members:
        m.policy.eval()
    return members


class _PartClock:
    """Adds the CPU seconds since the last lap to ``timings[part]`` (no-op without a dict)."""

    def __init__(self, timings: dict[str, float] | None) -> None:
        self.timings, self.last = timings, time.process_time()

    def lap(self, part: str) -> None:
        if self.timings is not None:
            now = time.process_time()
            self.timings[part] = self.timings.get(part, 0.0) + now - self.last
            self.last = now


def use_member_rng(member: Member) -> None:
    """Set torch's global RNG to what it holds after the member's solo ``train_run`` (before evaluating it)."""
    torch.set_rng_state(member.noise.get_state())


__all__ = ["VMAP_MAX_TOKENS", "Member", "build_member", "pick_mode", "train_ensemble", "use_member_rng"]
