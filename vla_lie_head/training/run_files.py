"""What a run directory holds between runs: its checks, its lock, its saved config, its validation history.

Kept apart from the loop (``trainer.py``) so the loop reads as its steps.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from accelerate import Accelerator

from vla_lie_head import policy_dir
from vla_lie_head.utils.lock import PathLock

from .checkpoint import TrainingProgress, latest_checkpoint, resume_candidates
from .config import TrainConfig, config_differences, config_from_yaml_text, config_to_yaml
from .metrics_log import read_metrics

CONFIG_FILE = "train_config.yaml"
POLICY_DIR = "policy"
LOCK_FILE = ".lock"


def check_run_dir(cfg: TrainConfig, resume: str | None) -> None:
    """Never start a fresh run on top of a run directory that holds finished work."""
    run_dir = cfg.run_dir
    if resume is None and latest_checkpoint(run_dir) is not None:
        raise FileExistsError(
            f"{run_dir} already holds checkpoints; pass --resume to continue that run, or pick another "
            "run.run_name / run.output_dir"
        )


def run_dir_lock(run_dir: Path) -> PathLock:
    """The run directory's lock (not taken yet): one trainer per run directory."""
    return PathLock(run_dir / LOCK_FILE, "run directory", " or pick another run.run_name / --run-dir")


def check_before_start(cfg: TrainConfig, resume: str | None) -> list[Path]:
    """What every process checks before it builds anything (the run directory locked): no fresh run on
    finished work, a ``resume`` that names something to load. Returns the checkpoints ``resume`` may load."""
    check_run_dir(cfg, resume)
    return resume_candidates(resume, cfg.run_dir) if resume is not None else []


def check_before_launch(cfg: TrainConfig, resume: str | None) -> None:
    """The checks a launch's processes start with, run in one process before any launcher: the lock is
    taken (so a run directory in use is refused) and released, and ``check_before_start`` runs under it."""
    with run_dir_lock(cfg.run_dir):
        check_before_start(cfg, resume)


def nan_message(step: int, loss: float, head: str, run_dir: Path) -> str:
    """What a non-finite loss leaves: the last checkpoint, if there is one (never claim one that is not)."""
    last = latest_checkpoint(run_dir)
    where = (f"the last checkpoint, {last}, is intact (continue from it with --resume, e.g. with a lower "
             f"optim.lr)" if last is not None else "no checkpoint was written yet")
    return f"step {step}: the loss is {loss} (head {head}); {where}"


def val_history(run_dir: Path) -> list[dict[str, Any]]:
    """The validation records of ``metrics.jsonl`` (each with its ``step``)."""
    return [{"step": r["step"], **{k: v for k, v in r.items() if k.startswith("val/")}}
            for r in read_metrics(run_dir) if r.get("split") == "val"]


def finished(run_dir: Path, step: int) -> bool:
    """The run ended at ``step``: its policy directory was written from that step."""
    meta_file = policy_dir.config_path(run_dir / POLICY_DIR)
    try:
        return json.loads(meta_file.read_text()).get("training_steps") == step
    except (OSError, ValueError):
        return False


def write_config(cfg: TrainConfig, resuming: bool) -> list[str]:
    """Save the resolved config; when resuming, return the keys that differ from the saved one."""
    path = cfg.run_dir / CONFIG_FILE
    diffs: list[str] = []
    if resuming and path.is_file():
        diffs = config_differences(config_from_yaml_text(path.read_text(), str(path)), cfg)
        if diffs:
            path.with_name(f"train_config.before_resume_{int(time.time())}.yaml").write_text(path.read_text())
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".yaml.tmp")
    tmp.write_text(config_to_yaml(cfg))
    tmp.replace(path)
    return diffs


def batch_stream(accelerator: Accelerator, loader, sampler, progress: TrainingProgress) -> Iterator[dict[str, Any]]:
    """Endless micro-batches continuing exactly at ``progress.micro_batches`` (epoch, offset in epoch)."""
    per_epoch = len(loader)
    epoch, offset = divmod(progress.micro_batches, per_epoch)
    while True:
        sampler.set_epoch(epoch)
        loader.set_epoch(epoch)
        source = accelerator.skip_first_batches(loader, offset) if offset else loader
        yield from source
        epoch, offset = epoch + 1, 0


class Averages:
    """Running means of the logged scalars between two log lines."""

    def __init__(self) -> None:
        self.sums: dict[str, float] = {}
        self.n = 0

    def add(self, values: dict[str, float]) -> None:
        for k, v in values.items():
            self.sums[k] = self.sums.get(k, 0.0) + float(v)
        self.n += 1

    def pop(self) -> dict[str, float]:
        out = {k: v / max(self.n, 1) for k, v in self.sums.items()}
        self.sums, self.n = {}, 0
        return out
