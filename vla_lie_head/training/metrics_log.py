"""Metrics as JSON lines (``metrics.jsonl`` in the run directory), mirrored to TensorBoard when installed.

Only the main process writes. On resume, records newer than the checkpoint (written by the run that
was interrupted after it) are dropped first, so the file reads as one uninterrupted run.
"""

from __future__ import annotations

import json
import logging
import math
import os
from pathlib import Path
from typing import Any

METRICS_FILE = "metrics.jsonl"
log = logging.getLogger(__name__)


def _clean(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)  # JSON has no NaN/inf; keep them visible rather than failing the run
    return v


def read_metrics(run_dir: str | Path) -> list[dict[str, Any]]:
    path = Path(run_dir) / METRICS_FILE
    if not path.is_file():
        return []
    out = []
    for line in path.read_text().splitlines():
        line = line.strip()
        if line:
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                continue  # a line cut short by a crash
    return out


def truncate_metrics(run_dir: str | Path, last_step: int, size_at_checkpoint: int | None = None) -> None:
    """Make the file read as it did when the checkpoint was written (rewritten atomically).

    ``size_at_checkpoint`` (the file's size then, kept in the checkpoint's marker) cuts exactly there, so
    records written after the checkpoint at the same step (the final validation, an error) do not stay
    and repeat after the resume; without it (older checkpoints) records with ``step <= last_step`` stay.
    """
    path = Path(run_dir) / METRICS_FILE
    if not path.is_file():
        return
    if size_at_checkpoint is not None and path.stat().st_size >= size_at_checkpoint:
        lines = path.read_bytes()[:size_at_checkpoint].decode("utf-8", "replace").splitlines()
        records = [json.loads(ln) for ln in lines if ln.strip() and _parses(ln)]
    else:
        records = read_metrics(run_dir)
    kept = [r for r in records if int(r.get("step", 0)) <= last_step]
    tmp = path.with_suffix(".jsonl.tmp")
    tmp.write_text("".join(json.dumps(r) + "\n" for r in kept))
    os.replace(tmp, path)


def _parses(line: str) -> bool:
    try:
        json.loads(line)
        return True
    except json.JSONDecodeError:
        return False


class MetricsLogger:
    """Append-only JSON-lines writer (+ optional TensorBoard); a no-op on non-main processes."""

    def __init__(self, run_dir: str | Path, enabled: bool, tensorboard: bool = True):
        self.enabled = enabled
        self.path = Path(run_dir) / METRICS_FILE
        self._tb = None
        if enabled:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            if tensorboard:
                try:
                    from torch.utils.tensorboard import SummaryWriter

                    self._tb = SummaryWriter(str(Path(run_dir) / "tensorboard"))
                except ImportError:  # not installed: JSON lines only (run.tensorboard means "when installed")
                    log.debug("tensorboard is not installed: metrics go to %s only", self.path)
                    self._tb = None

    def log(self, step: int, split: str, values: dict[str, Any]) -> None:
        if not self.enabled:
            return
        record = {"step": int(step), "split": split, **{k: _clean(v) for k, v in values.items()}}
        with self.path.open("a") as fh:
            fh.write(json.dumps(record) + "\n")
            fh.flush()
        if self._tb is not None:
            for k, v in values.items():
                if isinstance(v, (int, float)) and not isinstance(v, bool):
                    tag = k if "/" in k else f"{split}/{k}"
                    self._tb.add_scalar(tag, v, step)

    def size(self) -> int:
        """Bytes written so far (stored with each checkpoint, see ``truncate_metrics``)."""
        return self.path.stat().st_size if self.enabled and self.path.is_file() else 0

    def close(self) -> None:
        if self._tb is not None:
            self._tb.close()
            self._tb = None
