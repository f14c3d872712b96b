"""Atomic, resumable checkpoints on top of ``accelerate``'s ``save_state`` / ``load_state``.

A checkpoint is ``<run_dir>/checkpoints/step_XXXXXXXX/``. It is written into a hidden temporary
directory and renamed into place only once every process has finished writing and a ``checkpoint.json``
marker exists, so a crash while writing leaves the previous checkpoints untouched and is never mistaken
for a good one. Every file and the directory are fsync'ed before the rename (and the parent after it),
so a power loss cannot leave a renamed checkpoint whose files are still empty. Should the newest
checkpoint be unreadable all the same, resuming says which one and falls back to the one before. Old checkpoints are removed (renamed away first, then deleted) only after a new one is
complete. The global step lives in :class:`TrainingProgress`, registered with ``accelerate`` so it is
saved and restored together with the model, optimizer, scheduler and RNG states.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from accelerate import Accelerator
from accelerate.utils import DistributedType

from vla_lie_head.utils.atomic import swap_in_directory

CHECKPOINTS = "checkpoints"
MARKER = "checkpoint.json"
_NAME = re.compile(r"^step_(\d{8})$")
_TMP_PREFIX = ".tmp-"
_TRASH_PREFIX = ".trash-"


@dataclass
class TrainingProgress:
    """The loop's position: optimizer steps done and micro-batches drawn (which fixes the data order)."""

    step: int = 0
    micro_batches: int = 0  # micro-batches consumed so far (step x grad_accumulation_steps)
    samples_seen: int = 0  # global samples consumed

    def state_dict(self) -> dict[str, int]:
        return asdict(self)

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for k in ("step", "micro_batches", "samples_seen"):
            if k not in state:
                raise KeyError(f"checkpoint progress state lacks {k!r}; got keys {sorted(state)}")
            setattr(self, k, int(state[k]))


def checkpoint_name(step: int) -> str:
    return f"step_{step:08d}"


def list_checkpoints(run_dir: str | Path) -> list[Path]:
    """Completed checkpoints of a run, oldest first (temporary and half-deleted ones are ignored)."""
    root = Path(run_dir) / CHECKPOINTS
    if not root.is_dir():
        return []
    found = [p for p in root.iterdir() if p.is_dir() and _NAME.match(p.name) and (p / MARKER).is_file()]
    return sorted(found, key=lambda p: int(_NAME.match(p.name).group(1)))


def latest_checkpoint(run_dir: str | Path) -> Path | None:
    ckpts = list_checkpoints(run_dir)
    return ckpts[-1] if ckpts else None


def resolve_resume(resume: str | Path, run_dir: str | Path) -> Path:
    """``"latest"`` -> the run's newest checkpoint; a run directory -> its newest; else a checkpoint dir."""
    if str(resume) == "latest":
        ckpt = latest_checkpoint(run_dir)
        if ckpt is None:
            raise FileNotFoundError(f"--resume: no completed checkpoint under {Path(run_dir) / CHECKPOINTS}")
        return ckpt
    path = Path(resume)
    if (path / MARKER).is_file():
        return path
    if (path / CHECKPOINTS).is_dir():
        ckpt = latest_checkpoint(path)
        if ckpt is None:
            raise FileNotFoundError(f"--resume {path}: run directory has no completed checkpoint")
        return ckpt
    raise FileNotFoundError(
        f"--resume {path}: not a completed checkpoint (no {MARKER}) nor a run directory with {CHECKPOINTS}/"
    )


class CheckpointError(RuntimeError):
    """No checkpoint of the run could be read; the message names each one and why."""


def resume_candidates(resume: str | Path, run_dir: str | Path) -> list[Path]:
    """What ``--resume`` may load, best first: a given checkpoint alone, or a run's checkpoints newest first."""
    first = resolve_resume(resume, run_dir)
    path = Path(resume)
    if str(resume) == "latest" or (path / CHECKPOINTS).is_dir() and not (path / MARKER).is_file():
        return list(reversed(list_checkpoints(first.parent.parent)))
    return [first]


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_tree(path: str | Path) -> None:
    """Flush every file below ``path``, then the directories (deepest first), to the disk."""
    dirs = []
    for root, _, files in os.walk(path):
        dirs.append(Path(root))
        for name in files:
            with open(Path(root) / name, "rb") as fh:
                os.fsync(fh.fileno())
    for d in reversed(dirs):
        _fsync_dir(d)


def _trainable_keys(model) -> set[str]:
    """State-dict keys worth saving when frozen weights are rebuilt from the config: trainable params + buffers."""
    keys = {n for n, p in model.named_parameters() if p.requires_grad}
    keys |= {n for n, _ in model.named_buffers()}
    return keys


def _own_format(accelerator: Accelerator) -> bool:
    return accelerator.distributed_type not in (DistributedType.FSDP, DistributedType.DEEPSPEED)


def install_checkpoint_hooks(accelerator: Accelerator, trainable_only: bool) -> None:
    """Optionally save only trainable weights (+ buffers) of each prepared model; check keys strictly on load.

    Frozen weights (a LoRA run's 7B base) are rebuilt identically from the config on resume, so writing
    them every ``save_every`` steps would cost tens of GB for nothing. Does nothing under FSDP/DeepSpeed,
    whose own checkpoint formats apply.
    """
    if not _own_format(accelerator):
        return

    def save_hook(models, weights, output_dir):
        for i, (model, state) in enumerate(zip(models, weights)):
            keep = _trainable_keys(model)
            for k in [k for k in state if k not in keep]:
                del state[k]
            if not state:
                raise RuntimeError(f"checkpoint: model {i} has no trainable weights to save")

    def load_hook(models, input_dir):
        from safetensors import safe_open

        for i, model in enumerate(models):
            name = "model.safetensors" if i == 0 else f"model_{i}.safetensors"
            path = Path(input_dir) / name
            if not path.is_file():
                raise FileNotFoundError(f"{path}: checkpoint has no weights for model {i}")
            with safe_open(str(path), framework="pt") as fh:
                saved = set(fh.keys())
            full = set(model.state_dict().keys())
            expected = _trainable_keys(model) & full
            if saved != expected and saved != full:
                missing, extra = sorted(expected - saved)[:10], sorted(saved - full)[:10]
                raise KeyError(
                    f"{path}: weights do not match this model's trainable state "
                    f"(missing e.g. {missing}, unexpected e.g. {extra}); was it saved with another config?"
                )

    if trainable_only:
        accelerator.register_save_state_pre_hook(save_hook)
    accelerator.register_load_state_pre_hook(load_hook)


def save_checkpoint(
    accelerator: Accelerator, run_dir: str | Path, progress: TrainingProgress, keep_last: int, extra: dict | None = None
) -> Path:
    """Write the full training state atomically; every process must call this (each saves its RNG state)."""
    root = Path(run_dir) / CHECKPOINTS
    final = root / checkpoint_name(progress.step)
    tmp = root / f"{_TMP_PREFIX}{final.name}"
    if accelerator.is_main_process:
        root.mkdir(parents=True, exist_ok=True)
        shutil.rmtree(tmp, ignore_errors=True)  # left over from a crash while writing this same step
        tmp.mkdir()
    accelerator.wait_for_everyone()
    try:
        accelerator.save_state(str(tmp))
        accelerator.wait_for_everyone()
    except BaseException:
        if accelerator.is_main_process:
            shutil.rmtree(tmp, ignore_errors=True)
        raise
    if accelerator.is_main_process:
        meta = {"progress": progress.state_dict(), "num_processes": accelerator.num_processes,
                "time": time.time(), **(extra or {})}
        (tmp / MARKER).write_text(json.dumps(meta, indent=2))
        fsync_tree(tmp)  # the files' contents reach the disk before the rename makes them a checkpoint
        # a checkpoint of this very step may exist (e.g. rerun after resume): it is replaced
        swap_in_directory(tmp, final, root / f"{_TRASH_PREFIX}{final.name}")
        _fsync_dir(root)  # the rename itself
        prune_checkpoints(run_dir, keep_last)
    accelerator.wait_for_everyone()
    return final


def prune_checkpoints(run_dir: str | Path, keep_last: int) -> list[Path]:
    """Delete all but the newest ``keep_last`` completed checkpoints; returns what was removed."""
    ckpts = list_checkpoints(run_dir)
    removed = []
    for old in ckpts[: max(0, len(ckpts) - keep_last)]:
        trash = old.with_name(f"{_TRASH_PREFIX}{old.name}")
        old.rename(trash)  # first make it invisible to list_checkpoints, then delete
        shutil.rmtree(trash, ignore_errors=True)
        removed.append(old)
    return removed


def load_checkpoint(accelerator: Accelerator, checkpoint: str | Path, progress: TrainingProgress) -> dict:
    """Restore everything ``save_checkpoint`` wrote; returns the marker's metadata."""
    checkpoint = Path(checkpoint)
    meta = json.loads((checkpoint / MARKER).read_text())
    saved_procs = int(meta.get("num_processes", accelerator.num_processes))
    rng_file = checkpoint / f"random_states_{accelerator.process_index}.pkl"
    if not rng_file.is_file():
        # accelerate only logs a missing RNG file; a silent change of random streams breaks exact resume.
        raise FileNotFoundError(
            f"{rng_file}: missing; the checkpoint was written by {saved_procs} process(es), "
            f"this run has {accelerator.num_processes}"
        )
    # Keys were checked by the load hook; strict=False lets a trainable-only file load over rebuilt frozen weights.
    kwargs = {"strict": False} if _own_format(accelerator) else {}
    accelerator.load_state(str(checkpoint), **kwargs)
    if progress.step != int(meta["progress"]["step"]):
        raise RuntimeError(f"{checkpoint}: restored step {progress.step} != marker step {meta['progress']['step']}")
    return meta


def load_first_readable(
    accelerator: Accelerator, candidates: list[Path], progress: TrainingProgress, say: Callable[[str], None] = print
) -> tuple[Path, dict]:
    """Load the first checkpoint of ``candidates`` that reads; say which ones were unreadable and why.

    Only unreadable files (truncated, corrupt) fall back; a checkpoint that does not match this run
    (other weights, other process count: ``KeyError`` / ``FileNotFoundError``) is an error at once.
    Each attempt restores every saved object, so a failed partial load leaves nothing behind.
    """
    failures = []
    for i, ckpt in enumerate(candidates):
        try:
            return ckpt, load_checkpoint(accelerator, ckpt, progress)
        except (KeyError, FileNotFoundError):
            raise
        except Exception as err:  # safetensors, torch.load and json errors alike
            reason = f"{type(err).__name__}: {str(err).splitlines()[0][:200] if str(err) else ''}"
            failures.append(f"{ckpt} ({reason})")
            if i + 1 < len(candidates):
                say(f"[finetune] warning: checkpoint {ckpt} is unreadable ({reason}); "
                    f"falling back to {candidates[i + 1]}")
    others = "" if len(candidates) > 1 else "; pass --resume <checkpoint dir> to pick another checkpoint"
    raise CheckpointError("no readable checkpoint: " + "; ".join(failures) + others)
