"""The closing lines of a run: the first and the last validation side by side, with their units."""

from __future__ import annotations

import math
from typing import Any

UNITS = ("units: rot_err_deg in degrees; trans_err and action_l1 in raw action units (translation: 1 unit = "
         "0.05 m in LIBERO's controller); gripper_acc is the fraction of steps with the right gripper sign")


def summarize(result: Any) -> str:
    """Two lines comparing the first and the last validation (what ``finetune.py`` prints at the end)."""
    if not result.val_history:
        return "no validation was run (empty validation split)"
    keys = ("val/rot_err_deg", "val/trans_err", "val/gripper_acc", "val/action_l1")

    def line(v: dict[str, float]) -> str:
        return f"step {int(v['step']):>6}: " + "  ".join(
            f"{k[4:]}={v[k]:.4f}" for k in keys if k in v and math.isfinite(v[k]))

    first, last = result.first_val, result.last_val
    return f"validation {line(first)}\nvalidation {line(last)}\n{UNITS}"
