"""The privileged-state condition's encoder: an MLP in place of the VLA, with the VLA's output contract.

It reads the normalized proprio vector -- the robot's 8 numbers followed by each object's pose
(``data/object_state.py``) -- and returns one hidden state per action slot, ``(B, S, D)``, exactly what
``VLABackbone`` hands the adapter, so the adapter and every head are the VLA policy's, unchanged. The slots
share the MLP's state and differ by a learned embedding (as OFT's slots differ only by position). It
takes no images and no instruction: a policy built on it is one task's, and the harness renders no
camera for it (``VLAPolicy.needs_images``).
"""

from __future__ import annotations

from typing import Sequence

import torch
from torch import nn

from vla_lie_head.backbone.config import BackboneConfig


class StateEncoder(nn.Module):
    """``(images ignored, proprio_n (B, P), instructions ignored) -> (B, num_action_slots, hidden)``."""

    uses_images = False

    def __init__(self, cfg: BackboneConfig) -> None:
        super().__init__()
        self.config = cfg
        width = cfg.state_hidden_dim
        layers: list[nn.Module] = []
        size = cfg.proprio_dim
        for _ in range(cfg.state_num_layers):
            layers += [nn.Linear(size, width), nn.LayerNorm(width), nn.GELU()]
            size = width
        self.trunk = nn.Sequential(*layers)
        self.slot_embedding = nn.Parameter(0.02 * torch.randn(cfg.num_action_slots, width))
        self.out_norm = nn.LayerNorm(width)

    @property
    def hidden_size(self) -> int:
        return int(self.config.state_hidden_dim)

    def forward(self, images: torch.Tensor | None, proprio: torch.Tensor,
                instructions: Sequence[str] | None = None) -> torch.Tensor:
        if proprio.ndim != 2 or proprio.shape[1] != self.config.proprio_dim:
            raise ValueError(f"{self.config.name}: expected proprio (B, {self.config.proprio_dim}), got "
                             f"{tuple(proprio.shape)}")
        state = self.trunk(proprio.to(self.slot_embedding.dtype))
        return self.out_norm(state[:, None, :] + self.slot_embedding[None])


def build_state_encoder(cfg: BackboneConfig, device: str | torch.device | None = None) -> StateEncoder:
    """A fresh encoder initialized from ``cfg.seed`` (the global RNG is left as it was)."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(cfg.seed)
        model = StateEncoder(cfg)
    return model.to(device) if device is not None else model
