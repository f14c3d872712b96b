"""Train one head on one task from fresh true samples, with a validation curve to show the plateau.

Each step draws a batch of observations from a fixed pool (drawn once per task from the training seed)
with one fresh exact sample of the true chunk distribution each: the data are unlimited, so the curve
measures optimization and capacity, not overfitting. Every ``eval_every`` steps the validation set (its
own seed, the same for every head and training seed) gets the head's loss under fixed noise and the
energy distance of ``val_samples`` sampled chunks to ``val_truth`` true ones.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from .metrics import energy_distance
from .model import EncoderConfig, StatePolicy
from .task_base import StudyTask

VAL_SEED = 7_000_001


@dataclass
class TrainConfig:
    steps: int = 2000
    batch_size: int = 256
    lr: float = 1e-3
    weight_decay: float = 0.0
    decay_start: float = 0.5          # fraction of steps after which the lr decays (cosine) ...
    final_lr_fraction: float = 0.05   # ... to this fraction
    grad_clip: float = 1.0
    pool_scenes: int = 16384
    eval_every: int = 250
    val_scenes: int = 64
    val_truth: int = 32
    val_samples: int = 16
    num_inference_steps: int = 10
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    # runner: train the seeds of one task x head together (study/ensemble.py; each run's numbers as alone,
    # to float32 tolerance), not part of a run's configuration key
    ensemble_seeds: bool = False


def _lr_factor(step: int, cfg: TrainConfig) -> float:
    start = cfg.decay_start * cfg.steps
    if step < start:
        return 1.0
    frac = (step - start) / max(cfg.steps - start, 1)
    return cfg.final_lr_fraction + (1 - cfg.final_lr_fraction) * 0.5 * (1 + math.cos(math.pi * frac))


def sample_chunks(policy: StatePolicy, obs: np.ndarray, m: int, num_steps: int, seed: int,
                  sampler: str | None = None) -> np.ndarray:
    """``m`` sampled chunks per observation -> ``(N, m, H, 7)`` float64."""
    x = torch.as_tensor(np.repeat(obs, m, 0))
    gen = torch.Generator().manual_seed(seed)
    out = policy.predict(x, num_steps=num_steps, generator=gen, sampler=sampler).double().numpy()
    return out.reshape(obs.shape[0], m, *out.shape[1:])


def validate(policy: StatePolicy, task: StudyTask, val: dict[str, np.ndarray], cfg: TrainConfig) -> dict[str, float]:
    policy.eval()
    with torch.random.fork_rng():
        torch.manual_seed(VAL_SEED)
        with torch.no_grad():
            loss, _ = policy.loss(torch.as_tensor(val["obs"]), torch.as_tensor(val["actions"]))
        samples = sample_chunks(policy, val["obs"], cfg.val_samples, cfg.num_inference_steps, VAL_SEED)
    policy.train()
    return {"val_loss": float(loss), "val_energy": float(energy_distance(samples, val["truth"], task.rot_scale).mean())}


def validation_set(task: StudyTask, cfg: TrainConfig) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(VAL_SEED)
    scenes = task.draw_scenes(cfg.val_scenes, rng)
    truth = task.sample_truth(scenes, cfg.val_truth, rng)
    return {"obs": scenes.obs, "actions": truth[:, 0].astype(np.float32), "truth": truth}


def train_run(task: StudyTask, head: str, seed: int, cfg: TrainConfig,
              head_settings: dict[str, Any]) -> tuple[StatePolicy, list[dict[str, float]]]:
    """Train ``head`` on ``task`` with training seed ``seed``; returns the policy and its curve."""
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    pool = task.draw_scenes(cfg.pool_scenes, rng)
    stats_actions = task.sample_truth(pool, 1, rng)[:, 0]
    policy = StatePolicy(task, head, pool.obs, stats_actions, cfg.encoder, head_settings)
    opt = torch.optim.AdamW(policy.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    val = validation_set(task, cfg)
    curve: list[dict[str, float]] = []
    t0, losses = time.perf_counter(), []
    for step in range(1, cfg.steps + 1):
        for g in opt.param_groups:
            g["lr"] = cfg.lr * _lr_factor(step, cfg)
        idx = rng.integers(0, len(pool), cfg.batch_size)
        sub = pool.subset(idx)
        actions = task.sample_truth(sub, 1, rng)[:, 0].astype(np.float32)
        loss, _ = policy.loss(torch.as_tensor(sub.obs), torch.as_tensor(actions))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), cfg.grad_clip)
        opt.step()
        losses.append(float(loss.detach()))
        if step % cfg.eval_every == 0 or step == cfg.steps:
            row = {"step": step, "train_loss": float(np.mean(losses)), "seconds": time.perf_counter() - t0}
            row.update(validate(policy, task, val, cfg))
            curve.append(row)
            losses = []
    policy.eval()
    return policy, curve
