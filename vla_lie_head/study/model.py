"""Conditioning (a): the project's own heads on low-dimensional state through a small MLP encoder.

``StatePolicy`` = a standardizing MLP ``obs (B, d) -> features (B, H, F)`` + one head from
:func:`vla_lie_head.heads.registry.build_head` (the same classes the VLA uses; no parallel
implementation), so each head trains to a plateau in CPU minutes and the comparison is about the heads.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from vla_lie_head.geometry import build_geometry
from vla_lie_head.heads import StateStatistics, target_to_state
from vla_lie_head.heads.registry import HEAD_CONFIGS, build_head
from vla_lie_head.normalization import DimensionStatistics

from .sampler_rule import SamplerRule, reference_states
from .task_base import StudyTask


@dataclass
class EncoderConfig:
    hidden_dim: int = 256
    num_layers: int = 2
    feature_dim: int = 128
    # the standardized observation itself reaches the head beside the MLP's features (every head alike):
    # the fix for a conditioning bottleneck, measured by the linear probe of study/probe.py
    pass_observation: bool = False


class StateEncoder(nn.Module):
    """Standardized observation -> MLP -> ``(B, H, F)`` features (one linear read-out per chunk step)."""

    def __init__(self, obs_mean: np.ndarray, obs_std: np.ndarray, chunk_size: int, cfg: EncoderConfig) -> None:
        super().__init__()
        self.pass_observation = cfg.pass_observation
        self.register_buffer("obs_mean", torch.as_tensor(obs_mean, dtype=torch.float32))
        self.register_buffer("obs_std", torch.as_tensor(np.maximum(obs_std, 1e-3), dtype=torch.float32))
        layers: list[nn.Module] = []
        width = obs_mean.shape[0]
        for _ in range(cfg.num_layers):
            layers += [nn.Linear(width, cfg.hidden_dim), nn.GELU()]
            width = cfg.hidden_dim
        self.mlp = nn.Sequential(*layers)
        self.out = nn.Linear(width, chunk_size * cfg.feature_dim)
        self.chunk_size, self.feature_dim = chunk_size, cfg.feature_dim

    @property
    def output_dim(self) -> int:
        """Width of the features the head gets: the MLP's, plus the observation's with ``pass_observation``."""
        return self.feature_dim + (int(self.obs_mean.shape[0]) if self.pass_observation else 0)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        x = (obs.float() - self.obs_mean) / self.obs_std
        feats = self.out(self.mlp(x)).reshape(obs.shape[0], self.chunk_size, self.feature_dim)
        if not self.pass_observation:
            return feats
        return torch.cat([feats, x[:, None].expand(-1, self.chunk_size, -1)], dim=-1)


def head_config(head: str, task: StudyTask, settings: dict[str, Any]) -> dict[str, Any]:
    """The head's config dict for ``task``: chunk size, and for score heads rotation scale and target.

    ``settings`` holds keys for every head (``l1``, ``score``) from the study YAML. The l1 head regresses
    the 7-D targets as they are (for pose tasks: position and rotvec / pi, all in [-1, 1]).
    """
    cls = HEAD_CONFIGS[head]
    cfg: dict[str, Any] = {"name": head, "chunk_size": task.chunk_size}
    cfg.update(settings.get("l1" if head == "l1" else "score") or {})
    if head != "l1":
        cfg.update(rot_scale=task.rot_scale, target=task.target)
    unknown = sorted(set(cfg) - {f.name for f in dataclasses.fields(cls)})
    if unknown:
        raise ValueError(f"study head settings for {head!r}: {unknown} are not fields of {cls.__name__}")
    return cfg


class StatePolicy(nn.Module):
    """Encoder + head; speaks the task's 7-D actions on both sides.

    ``settings["sampler_rule"]`` (score heads; a :class:`SamplerRule` as a dict): the sampler settings follow
    it (sigma_max from the geometry's own state spread, the exact t = 1 marginal as the prior); the values it
    chose are kept in ``self.sampler_settings`` so every run records them.
    """

    def __init__(self, task: StudyTask, head: str, obs: np.ndarray, actions: np.ndarray,
                 encoder: EncoderConfig, settings: dict[str, Any]) -> None:
        super().__init__()
        self.head_name = head
        self.encoder = StateEncoder(obs.mean(0), obs.std(0), task.chunk_size, encoder)
        stats = DimensionStatistics.from_samples(actions.reshape(-1, 7))
        cfg = head_config(head, task, settings)
        self.sampler_settings: dict[str, Any] = {}
        if head == "l1":
            self.head = build_head(cfg, self.encoder.output_dim, stats)
            return
        # exact statistics of the training targets in the geometry's own state space
        geo = build_geometry(cfg.get("geometry") or head, rot_scale=task.rot_scale)
        states = target_to_state(geo, torch.as_tensor(actions, dtype=torch.float64), task.target)
        state_stats = StateStatistics.from_states(states)
        if settings.get("sampler_rule") is not None:  # one value per task and geometry, whatever the seed
            rule = SamplerRule(**settings["sampler_rule"])
            cfg.update(rule.settings(geo, StateStatistics.from_states(reference_states(task, geo)).std))
            self.sampler_settings = {k: cfg[k] for k in ("sigma_max", "prior")}
        self.head = build_head(cfg, self.encoder.output_dim, stats, state_stats=state_stats, target_states=states)

    def loss(self, obs: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
        return self.head.loss(self.encoder(obs), actions)

    @torch.no_grad()
    def predict(self, obs: torch.Tensor, num_steps: int | None = None,
                generator: torch.Generator | None = None, sampler: str | None = None) -> torch.Tensor:
        """Chunks ``(B, H, 7)``; ``sampler`` overrides a score head's configured sampler for this call."""
        cfg = getattr(self.head, "cfg", None)
        if sampler is None or not hasattr(cfg, "sampler"):
            return self.head.predict(self.encoder(obs), num_steps=num_steps, generator=generator)
        saved, cfg.sampler = cfg.sampler, sampler
        try:
            return self.head.predict(self.encoder(obs), num_steps=num_steps, generator=generator)
        finally:
            cfg.sampler = saved
