"""Refuse weights with NaN or infinity when they are loaded, not when every episode crashes on them."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import torch


def check_finite_tensors(state: Mapping[str, torch.Tensor], where: str | Path) -> None:
    """Raise a one-line ``ValueError`` naming ``where`` and the first tensor holding a non-finite value."""
    for name, tensor in state.items():
        if not tensor.is_floating_point() and not tensor.is_complex():
            continue
        bad = int((~torch.isfinite(tensor)).sum())
        if bad:
            raise ValueError(f"{where}: tensor {name!r} holds {bad} non-finite values (of {tensor.numel()}); the "
                             "weights are broken (a diverged run?): export an earlier checkpoint")
