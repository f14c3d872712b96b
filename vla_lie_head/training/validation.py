"""Validation action error: predict chunks as at inference, score them against the demonstrations.

Prediction is the policy's one prediction path (``VLAPolicy.predict_batch`` -> ``predict_chunk``: one
backbone call, then the head's sampler) on batches that the data pipeline's processor already brought to
the model's image size; each sample's sampler noise comes from its own generator seeded by the sample index, so the numbers are reproducible and do
not depend on the batch split or the number of processes. Errors are the project's one definition
(:mod:`vla_lie_head.analysis.errors`): geodesic rotation angle and the distance of the commanded
translations ``a[0:3]``, the same for every head, so heads are compared on equal terms.
"""

from __future__ import annotations

import math
import random
from typing import Any

import numpy as np
import torch
from accelerate import Accelerator

from vla_lie_head.analysis.errors import rotation_error, translation_error
from vla_lie_head.contract import ACTION_DIM

VAL_NOISE_SEED = 1_000_003  # offset of the per-sample validation noise seeds


def action_errors(pred: torch.Tensor, target: torch.Tensor, rot_scale: float = 0.5) -> dict[str, torch.Tensor]:
    """Per sample and chunk step ``(B, H)``: rotation error (deg), translation error, gripper agreement, L1.

    ``pred`` and ``target`` are raw chunks ``(B, H, 7)``; the gripper agrees when both have the same sign
    (LIBERO: -1 open, +1 close). Computed in float64 so the metric itself adds no rounding.
    """
    if pred.shape != target.shape or pred.shape[-1] != ACTION_DIM:
        raise ValueError(f"action_errors: pred {tuple(pred.shape)} and target {tuple(target.shape)} must be "
                         f"(B, H, {ACTION_DIM})")
    p, t = pred.double(), target.double()
    rot, trans = rotation_error(p, t, rot_scale), translation_error(p, t)
    grip = (torch.sign(p[..., 6]) == torch.sign(t[..., 6])).double()
    l1 = (p - t).abs().mean(-1)
    return {"rot_err_deg": rot * (180.0 / math.pi), "trans_err": trans, "gripper_acc": grip, "action_l1": l1}


def _rot_scale(head_cfg: Any) -> float:
    """The head's action -> twist rotation scale (the L1 head has none: the conventions' default 0.5)."""
    return float(getattr(head_cfg, "rot_scale", 0.5))


def _rng_devices() -> list[int]:
    return [torch.cuda.current_device()] if torch.cuda.is_available() else []


def validation_seeds(batch: dict[str, Any], seed: int) -> list[int]:
    """One sampler seed per sample, from its dataset index: independent of the batch split and processes."""
    return [seed + VAL_NOISE_SEED + int(i) for i in batch["index"].tolist()]


def evaluate(
    accelerator: Accelerator, model, loader, num_steps: int | None = None, seed: int = 0
) -> dict[str, float]:
    """Mean validation errors over ``loader`` (sharded across processes, gathered without duplicates).

    Runs under saved-and-restored global RNG states (torch, numpy, python), so validating or not never
    changes the training run's random streams (exact resume relies on that).
    """
    policy = accelerator.unwrap_model(model)
    was_training = policy.training
    policy.eval()
    rot_scale = _rot_scale(policy.config.head)
    sums: dict[str, float] = {}
    count = 0
    py_state, np_state = random.getstate(), np.random.get_state()
    try:
        with torch.random.fork_rng(devices=_rng_devices()):
            for batch in loader:
                with accelerator.autocast():
                    chunk = policy.predict_batch(batch, num_steps=num_steps, seeds=validation_seeds(batch, seed))
                errs = action_errors(chunk.float(), batch["actions"].to(chunk.device).float(), rot_scale)
                per_sample = torch.stack([errs[k].mean(-1) for k in sorted(errs)], -1)  # (B, 4), float64
                per_sample = accelerator.gather_for_metrics(per_sample.float().contiguous())
                for j, k in enumerate(sorted(errs)):
                    sums[k] = sums.get(k, 0.0) + float(per_sample[:, j].double().sum())
                count += int(per_sample.shape[0])
    finally:
        random.setstate(py_state)
        np.random.set_state(np_state)
        policy.train(was_training)
    if count == 0:
        raise ValueError("validation: the validation loader produced no samples")
    out = {f"val/{k}": v / count for k, v in sums.items()}
    out["val/num_samples"] = float(count)
    return out
