"""The ``l1`` head: OpenVLA-OFT's baseline, an MLP-ResNet regressing the normalized chunk with L1.

Per chunk step the input is the step's 7 action-slot hidden states concatenated (``F = 7 D``); the
hidden width is the backbone width ``D = F / 7`` and there are 2 residual blocks, so with OpenVLA-7B
dimensions (D = 4096) the parameter count equals OFT's ``L1RegressionActionHead`` (151,117,831).

Units: training targets are the raw actions normalized with ``BOUNDS_Q99`` (the statistics' mask leaves
the gripper as is, as OFT does). At prediction, with ``clip_output`` (the default), the network output is
clipped to [-1, 1] in normalized units (the range the targets occupy), unnormalized, and clipped again to
the raw action box [-1, 1]. OFT does neither: its ``_unnormalize_actions`` (``modeling_prismatic.py``)
unnormalizes the raw output; ``clip_output: false`` reproduces that (the OFT-checkpoint policy uses it;
the controller clips its input to [-1, 1] anyway, and the harness binarizes the gripper). Deterministic: ``num_steps``
and ``generator`` are accepted for the common API and ignored; the trajectory is an empty list.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from vla_lie_head.contract import DEFAULT_SHAPES
from vla_lie_head.heads.base import ACTION_DIM, ActionHead, Generators
from vla_lie_head.heads.layers import MLPResNet
from vla_lie_head.normalization import DimensionStatistics

_EPS = 1e-8  # as vla_lie_head.normalization


@dataclass
class L1HeadConfig:
    name: str = "l1"
    hidden_dim: int | None = None  # None: the backbone width, feature_dim // 7 (OFT)
    num_blocks: int = 2
    chunk_size: int = DEFAULT_SHAPES.chunk_size  # a policy sets it to its own (PolicyConfig)
    clip_output: bool = True  # False: OFT's behaviour (no clipping before or after unnormalizing)

    def __post_init__(self) -> None:
        if self.name != "l1":
            raise ValueError(f"L1HeadConfig.name must be 'l1', got {self.name!r}")
        if self.hidden_dim is not None and int(self.hidden_dim) < 1:
            raise ValueError(f"L1HeadConfig.hidden_dim must be positive or null, got {self.hidden_dim}")
        if int(self.num_blocks) < 0 or int(self.chunk_size) < 1:
            raise ValueError(
                f"L1HeadConfig: num_blocks must be >= 0 and chunk_size >= 1, got {self.num_blocks}, {self.chunk_size}"
            )


class L1RegressionHead(ActionHead):
    """MLP-ResNet ``(B, H, 7 D) -> (B, H, 7)`` on normalized actions; loss = mean |pred - target|."""

    name = "l1"

    def __init__(self, cfg: L1HeadConfig, feature_dim: int, action_stats: DimensionStatistics) -> None:
        super().__init__(feature_dim, cfg.chunk_size)
        if action_stats.dim != ACTION_DIM:
            raise ValueError(f"l1 head: action statistics have {action_stats.dim} dims, expected {ACTION_DIM}")
        if cfg.hidden_dim is None and feature_dim % ACTION_DIM:
            raise ValueError(
                f"l1 head: feature_dim {feature_dim} is not 7 x backbone width; set hidden_dim explicitly"
            )
        self.cfg = cfg
        hidden = int(cfg.hidden_dim) if cfg.hidden_dim is not None else feature_dim // ACTION_DIM
        self.model = MLPResNet(cfg.num_blocks, feature_dim, hidden, ACTION_DIM)
        self.register_buffer("q01", torch.as_tensor(np.asarray(action_stats.q01), dtype=torch.float32))
        self.register_buffer("q99", torch.as_tensor(np.asarray(action_stats.q99), dtype=torch.float32))
        self.register_buffer("norm_mask", torch.as_tensor(np.asarray(action_stats.mask, dtype=bool)))

    # The maps of vla_lie_head.normalization on buffers (device-resident, saved with the head);
    # tests/heads check they agree with normalize_bounds_q99 / unnormalize_bounds_q99 exactly.
    def normalize(self, actions: torch.Tensor) -> torch.Tensor:
        y = (2.0 * (actions - self.q01) / (self.q99 - self.q01 + _EPS) - 1.0).clamp(-1.0, 1.0)
        return torch.where(self.norm_mask, y, actions)

    def unnormalize(self, y: torch.Tensor) -> torch.Tensor:
        x = 0.5 * (y + 1.0) * (self.q99 - self.q01 + _EPS) + self.q01
        return torch.where(self.norm_mask, x, y)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        """Normalized prediction ``(B, H, 7)`` (unclipped)."""
        return self.model(features.to(self.param_dtype)).float()

    def loss_terms(self, features: torch.Tensor, actions: torch.Tensor) -> dict[str, torch.Tensor]:
        """The loss and its parts as tensors (no host sync: usable under ``torch.func.vmap``)."""
        self.check_actions(features, actions)
        target = self.normalize(actions.float())
        err = (self(features) - target).abs()
        return {"loss": err.mean(), "l1_xyz": err[..., :3].mean(), "l1_rot": err[..., 3:6].mean(),
                "l1_gripper": err[..., 6].mean()}

    def loss(self, features: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
        terms = self.loss_terms(features, actions)
        return terms["loss"], {k: float(v.detach()) for k, v in terms.items()}

    @torch.no_grad()
    def predict(
        self,
        features: torch.Tensor,
        *,
        num_steps: int | None = None,
        generator: Generators = None,
        return_trajectory: bool = False,
    ) -> torch.Tensor | tuple[torch.Tensor, list[torch.Tensor]]:
        self.check_features(features)
        if num_steps is not None:
            self.check_num_steps(num_steps, "l1 head")
        if not self.cfg.clip_output:
            chunk = self.unnormalize(self(features))
        else:
            chunk = self.unnormalize(self(features).clamp(-1.0, 1.0)).clamp(-1.0, 1.0)
        return (chunk, []) if return_trajectory else chunk


def build_l1_head(cfg: L1HeadConfig, feature_dim: int, action_stats: DimensionStatistics) -> L1RegressionHead:
    return L1RegressionHead(cfg, feature_dim, action_stats)
