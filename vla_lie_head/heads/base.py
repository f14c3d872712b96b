"""The contract every action head fulfils (docs/architecture.md, "heads"), and its input checks.

A head takes adapter features ``(B, H, F)`` and speaks raw LIBERO action units on both sides, so the
policy, the trainer and the evaluator never need to know which head they hold. The checks live here
once, so every head rejects a wrong shape with the same clear message.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import torch
from torch import nn

from vla_lie_head.contract import ACTION_DIM  # noqa: F401  (re-exported: heads import it from here)

Generators = torch.Generator | list[torch.Generator] | tuple[torch.Generator, ...] | None


class ActionHead(nn.Module, ABC):
    """Base class of the three heads: ``loss`` for training, ``predict`` for inference."""

    name: str = "head"

    def __init__(self, feature_dim: int, chunk_size: int) -> None:
        super().__init__()
        if feature_dim <= 0 or chunk_size <= 0:
            raise ValueError(
                f"{self.name} head: feature_dim and chunk_size must be positive, got {feature_dim}, {chunk_size}"
            )
        self.feature_dim = int(feature_dim)
        self.chunk_size = int(chunk_size)

    @abstractmethod
    def loss(self, features: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
        """Scalar training loss from features ``(B, H, F)`` and raw actions ``(B, H, 7)``, plus logged floats."""

    @abstractmethod
    def predict(
        self,
        features: torch.Tensor,
        *,
        num_steps: int | None = None,
        generator: Generators = None,
        return_trajectory: bool = False,
    ) -> torch.Tensor | tuple[torch.Tensor, list[torch.Tensor]]:
        """Raw action chunk ``(B, H, 7)`` in [-1, 1]; with ``return_trajectory`` also the clean estimates."""

    # ------------------------------------------------------------------ input checks
    def check_features(self, features: torch.Tensor) -> None:
        """Raise naming the expected ``(B, chunk_size, feature_dim)`` if ``features`` does not match."""
        if not isinstance(features, torch.Tensor):
            raise TypeError(f"{self.name} head: features must be a torch.Tensor, got {type(features).__name__}")
        if features.ndim != 3 or features.shape[1] != self.chunk_size or features.shape[2] != self.feature_dim:
            raise ValueError(
                f"{self.name} head: features must have shape (B, {self.chunk_size}, {self.feature_dim}), "
                f"got {tuple(features.shape)}"
            )
        if features.shape[0] == 0:
            raise ValueError(f"{self.name} head: features have an empty batch")
        if not features.is_floating_point():
            raise TypeError(f"{self.name} head: features must be floating point, got {features.dtype}")

    def check_actions(self, features: torch.Tensor, actions: torch.Tensor) -> None:
        """Raise unless ``actions`` is ``(B, chunk_size, 7)`` with the batch size of ``features``."""
        self.check_features(features)
        expected = (features.shape[0], self.chunk_size, ACTION_DIM)
        if not isinstance(actions, torch.Tensor) or tuple(actions.shape) != expected:
            got = tuple(actions.shape) if isinstance(actions, torch.Tensor) else type(actions).__name__
            raise ValueError(f"{self.name} head: actions must have shape {expected} (raw LIBERO units), got {got}")
        if not actions.is_floating_point():
            raise TypeError(f"{self.name} head: actions must be floating point, got {actions.dtype}")

    @staticmethod
    def check_num_steps(num_steps: int, where: str) -> int:
        if isinstance(num_steps, bool) or not isinstance(num_steps, int) or num_steps < 1:
            raise ValueError(f"{where}: num_steps must be a positive int, got {num_steps!r}")
        return num_steps

    @property
    def param_dtype(self) -> torch.dtype:
        return next(self.parameters()).dtype

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())
