"""The training loop behind ``scripts/finetune.py``: one loop for one CPU, one GPU, many GPUs or nodes.

``accelerate`` owns devices, processes, mixed precision and the state files; this module owns the order
of things: data order (a pure function of seed and epoch, see ``data_order``), gradient accumulation,
validation at step 0 / every ``eval_every`` / at the end, atomic checkpoints, exact resume, and the final
policy directory. Batches are split across processes (``split_batches``), so a run with P processes and
per-process batch b sees exactly the global batches of a one-process run with batch P x b.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from accelerate import Accelerator, DataLoaderConfiguration, DistributedDataParallelKwargs
from accelerate.utils import broadcast_object_list, set_seed
from tqdm.auto import tqdm

from vla_lie_head.utils.lock import LockedError, PathLock

from .checkpoint import (CHECKPOINTS, TrainingProgress, checkpoint_name, install_checkpoint_hooks,
                         load_first_readable, save_checkpoint)
from .config import TrainConfig
from .data_setup import build_datasets, build_loaders, fit_policy_to_data
from .metrics_log import MetricsLogger, truncate_metrics
from .optim import build_optimizer, build_scheduler
from .run_files import (
    CONFIG_FILE,
    LOCK_FILE,
    POLICY_DIR,
    Averages,
    batch_stream,
    check_before_start,
    finished,
    nan_message,
    run_dir_lock,
    val_history,
    write_config,
)
from .stop_signals import StopRequest, TrainingStopped
from .summary import UNITS, summarize  # re-exported: the closing lines of a run
from .validation import evaluate

__all__ = ["CONFIG_FILE", "LOCK_FILE", "POLICY_DIR", "TrainResult", "TrainingStopped", "make_accelerator",
           "summarize", "train"]

StepCallback = Callable[[int], None]


@dataclass
class TrainResult:
    run_dir: Path
    policy_dir: Path
    steps: int
    val_history: list[dict[str, float]] = field(default_factory=list)  # each with "step"

    @property
    def first_val(self) -> dict[str, float] | None:
        return self.val_history[0] if self.val_history else None

    @property
    def last_val(self) -> dict[str, float] | None:
        return self.val_history[-1] if self.val_history else None


def make_accelerator(cfg: TrainConfig) -> Accelerator:
    """``cpu=True`` when there is no CUDA device: only then do 2 CPU processes join one gloo group.

    ``rng_types=[]``: the data order is a pure function of (seed, epoch), so no generator needs to be
    synchronized across processes at each epoch (and the data package's sampler has no torch generator).
    """
    return Accelerator(
        cpu=not torch.cuda.is_available(),
        rng_types=[],
        mixed_precision=cfg.optim.mixed_precision,
        dataloader_config=DataLoaderConfiguration(split_batches=True, even_batches=True),
        kwargs_handlers=[DistributedDataParallelKwargs(find_unused_parameters=False)],
    )


def _lock_run_dir(accelerator: Accelerator, run_dir: Path) -> PathLock | None:
    """The main process locks the run directory; every process raises the same refusal if it is taken."""
    lock, refusal = None, None
    if accelerator.is_main_process:
        try:
            lock = run_dir_lock(run_dir).acquire()
        except LockedError as err:
            refusal = str(err)
    if accelerator.num_processes > 1:
        refusal = broadcast_object_list([refusal])[0]
    if refusal is not None:
        raise LockedError(refusal)
    return lock


def train(cfg: TrainConfig, resume: str | None = None, callbacks: Sequence[StepCallback] = ()) -> TrainResult:
    """Run (or continue, with ``resume`` = ``"latest"`` / a path) the training described by ``cfg``.

    The run directory is locked for the whole run: a second trainer on it is refused. SIGTERM or SIGUSR1
    during the loop: a checkpoint of the last finished step, then :class:`TrainingStopped` (``stop_signals``).
    """
    if cfg.run.num_threads is not None:
        torch.set_num_threads(cfg.run.num_threads)
    accelerator = make_accelerator(cfg)
    lock = _lock_run_dir(accelerator, cfg.run_dir)
    try:
        return _train(cfg, accelerator, resume, callbacks)
    finally:
        if lock is not None:
            lock.release()


def _train(cfg: TrainConfig, accelerator: Accelerator, resume: str | None,
           callbacks: Sequence[StepCallback]) -> TrainResult:
    """The run in its named steps: build, restore, announce, the loop, the end."""
    run = _Training(cfg, accelerator, callbacks)
    run.build(resume)
    if run.restore():
        return TrainResult(run.run_dir, run.run_dir / POLICY_DIR, run.progress.step, val_history(run.run_dir))
    run.announce()
    return run.loop()


class _Training:
    """One run's state between the steps of ``train`` (the loop's objects, the time not spent training)."""

    def __init__(self, cfg: TrainConfig, accelerator: Accelerator, callbacks: Sequence[StepCallback]):
        self.cfg, self.acc, self.callbacks = cfg, accelerator, callbacks
        self.run_dir = cfg.run_dir
        self.main = accelerator.is_main_process
        self.paused_s = 0.0  # seconds spent validating / checkpointing since the last log line (not training)
        self.accum, self.max_steps = cfg.optim.grad_accumulation_steps, cfg.optim.max_steps
        self.global_batch = cfg.optim.batch_size * accelerator.num_processes * self.accum
        self.stop = StopRequest()

    def build(self, resume: str | None) -> None:
        """Check the run directory, then the data, the policy, the optimizer; prepared by accelerate."""
        cfg, acc = self.cfg, self.acc
        # on every process: one process raising alone would leave the others waiting
        self.candidates = check_before_start(cfg, resume)
        self.checkpoint = self.candidates[0] if self.candidates else None
        acc.wait_for_everyone()
        set_seed(cfg.seed)  # identical model init on every process
        with acc.main_process_first():
            self.train_ds, self.val_ds, stats = build_datasets(cfg, say=acc.print)
        # Imported here, not at the top: the backbone (transformers, timm) takes seconds to import, and the
        # command's --help, --print-config and config checks do not need it.
        from vla_lie_head.policy import VLAPolicy

        cfg.policy = fit_policy_to_data(cfg.policy, self.train_ds)  # the state encoder's objects come from the data
        self.policy = VLAPolicy(cfg.policy, stats)
        optimizer = build_optimizer(self.policy, cfg.optim)
        scheduler = build_scheduler(optimizer, cfg.optim)
        train_loader, val_loader = build_loaders(cfg, acc.num_processes, self.train_ds, self.val_ds)
        self.sampler = train_loader.sampler  # the data package's EpochSampler; prepare() keeps this very object
        self.model, self.optimizer, self.train_loader, self.scheduler = acc.prepare(
            self.policy, optimizer, train_loader, scheduler)
        self.val_loader = acc.prepare_data_loader(val_loader) if val_loader is not None else None
        self.progress = TrainingProgress()
        acc.register_for_checkpointing(self.progress)
        install_checkpoint_hooks(acc, trainable_only=not cfg.run.save_frozen_weights)

    def restore(self) -> bool:
        """Save the config and load the checkpoint to resume from; True if the run is already finished."""
        cfg, acc = self.cfg, self.acc
        self.diffs = write_config(cfg, resuming=self.checkpoint is not None) if self.main else []
        if self.checkpoint is not None:
            self.checkpoint, meta = load_first_readable(acc, self.candidates, self.progress, say=acc.print)
            if self.progress.step >= cfg.optim.max_steps and finished(self.run_dir, self.progress.step):
                acc.print(
                    f"[finetune] {self.run_dir} is already at max_steps={cfg.optim.max_steps} (step "
                    f"{self.progress.step}) and its policy is saved; nothing to do. To train it further: "
                    "--resume --set optim.max_steps=<more>")
                return True
            if self.main:
                truncate_metrics(self.run_dir, self.progress.step, meta.get("metrics_bytes"))
        else:
            set_seed(cfg.seed, device_specific=True)  # independent noise streams per process from here on
        acc.wait_for_everyone()
        return False

    def announce(self) -> None:
        """Open the metrics log and say what runs where."""
        cfg, acc = self.cfg, self.acc
        self.logger = MetricsLogger(self.run_dir, enabled=self.main, tensorboard=cfg.run.tensorboard)
        self.result = TrainResult(run_dir=self.run_dir, policy_dir=self.run_dir / POLICY_DIR, steps=self.progress.step)
        if self.checkpoint is not None:  # the validations before the resume (step 0 first), for the closing summary
            self.result.val_history = val_history(self.run_dir) if self.main else []
        if not self.main:
            return
        n_train = sum(p.numel() for p in self.policy.parameters() if p.requires_grad)
        where = f"resuming from {self.checkpoint} at step {self.progress.step}" if self.checkpoint else "fresh start"
        n_val = len(self.val_ds) if self.val_ds is not None else 0
        acc.print(
            f"[finetune] head={cfg.head_name} run_dir={self.run_dir} processes={acc.num_processes} "
            f"device={acc.device} mixed_precision={cfg.optim.mixed_precision} global_batch={self.global_batch} "
            f"train_samples={len(self.train_ds)} val_samples={n_val} trainable_params={n_train} ({where})"
        )
        if self.diffs:
            acc.print(f"[finetune] warning: the config differs from the saved one in {self.diffs}")

    def validate(self, step: int) -> None:
        if self.val_loader is None:
            return
        t0 = time.perf_counter()
        values = evaluate(self.acc, self.model, self.val_loader, self.cfg.run.val_num_sampling_steps,
                          seed=self.cfg.seed)
        values["val/seconds"] = time.perf_counter() - t0
        self.paused_s += values["val/seconds"]
        self.result.val_history.append({"step": step, **values})
        self.logger.log(step, "val", values)
        if self.main:
            shown = ", ".join(f"{k[4:]}={v:.4g}" for k, v in values.items() if k != "val/seconds")
            tqdm.write(f"[finetune] step {step} validation: {shown}")  # on its own line, not glued to the bar

    def save(self, step: int) -> None:
        t0 = time.perf_counter()
        save_checkpoint(self.acc, self.run_dir, self.progress, self.cfg.run.keep_last,
                        extra={"head": self.cfg.head_name, "max_steps": self.max_steps,
                               "metrics_bytes": self.logger.size()})
        self.paused_s += time.perf_counter() - t0

    def optimizer_step(self, stream: Iterator[dict[str, Any]], averages: Averages) -> tuple[list, list[int], Any]:
        """One optimizer step over ``accum`` micro-batches (gradients synchronized on the last one only)."""
        acc, model = self.acc, self.model
        model.train()
        step_ids: list[int] = []
        losses = []
        for k in range(self.accum):
            batch = next(stream)
            if self.cfg.run.log_sample_ids:
                step_ids.extend(acc.gather(batch["index"].to(acc.device)).tolist())
            sync = contextlib.nullcontext() if k == self.accum - 1 else acc.no_sync(model)
            with sync:
                loss, info = model(batch)
                if not torch.isfinite(loss):
                    raise FloatingPointError(nan_message(self.progress.step + 1, loss.item(), self.cfg.head_name,
                                                         self.run_dir))
                acc.backward(loss / self.accum)
            self.progress.micro_batches += 1
            losses.append(loss.detach())
            averages.add({k2: v for k2, v in info.items() if isinstance(v, (int, float))})
        grad_norm = None
        if self.cfg.optim.max_grad_norm is not None:
            grad_norm = acc.clip_grad_norm_(model.parameters(), self.cfg.optim.max_grad_norm)
        self.optimizer.step()
        self.scheduler.step()
        self.optimizer.zero_grad(set_to_none=True)
        self.progress.step += 1
        self.progress.samples_seen += self.global_batch
        return losses, step_ids, grad_norm

    def log_line(self, losses: list, step_ids: list[int], grad_norm: Any, averages: Averages,
                 samples_since: int, t_last: float) -> dict[str, Any]:
        """The head's own terms (averaged since the last line) and the loss, averaged over processes."""
        head_terms = averages.pop()
        keys = sorted(head_terms)
        local = torch.tensor([float(torch.stack(losses).mean())] + [head_terms[k] for k in keys],
                             dtype=torch.float64, device=self.acc.device)
        reduced = self.acc.reduce(local, reduction="mean").tolist()
        dt = max(time.perf_counter() - t_last - self.paused_s, 1e-9)
        values = {**{f"head/{k}": v for k, v in zip(keys, reduced[1:])},
                  "loss": reduced[0], "lr": self.scheduler.get_last_lr()[0],
                  "samples_per_s": samples_since / dt, "samples_seen": self.progress.samples_seen}
        if grad_norm is not None:
            values["grad_norm"] = float(grad_norm)
        if step_ids:
            values["sample_ids"] = step_ids
        self.logger.log(self.progress.step, "train", values)
        return values

    def loop(self) -> TrainResult:
        """Validate at step 0, train to ``max_steps`` (logging, checkpoints, validations), then the end."""
        cfg, progress = self.cfg, self.progress
        bar = tqdm(total=self.max_steps, initial=progress.step, disable=not (self.main and cfg.run.progress_bar),
                   desc=f"finetune[{cfg.head_name}]", dynamic_ncols=True)
        averages = Averages()
        last_saved = progress.step if self.checkpoint is not None else -1
        try:
            self.stop.install()
            if progress.step == 0:
                self.validate(0)
            stream = batch_stream(self.acc, self.train_loader, self.sampler, progress)
            t_last, samples_since, self.paused_s = time.perf_counter(), 0, 0.0
            while progress.step < self.max_steps:
                losses, step_ids, grad_norm = self.optimizer_step(stream, averages)
                samples_since += self.global_batch
                step = progress.step
                log_every = cfg.run.log_every
                if log_every and (step % log_every == 0 or step == self.max_steps) or cfg.run.log_sample_ids:
                    values = self.log_line(losses, step_ids, grad_norm, averages, samples_since, t_last)
                    bar.set_postfix(loss=f"{values['loss']:.4f}", samples_s=f"{values['samples_per_s']:.1f}")
                    t_last, samples_since, self.paused_s = time.perf_counter(), 0, 0.0
                bar.update(1)
                last_saved = self.between_steps(step, last_saved)
                self.stop_if_asked(step, last_saved)
            self.finish(last_saved)
        except BaseException as e:
            if not isinstance(e, TrainingStopped):
                self.logger.log(progress.step, "error", {"error": f"{type(e).__name__}: {e}"})
            raise
        finally:
            self.stop.uninstall()
            bar.close()
            self.logger.close()
        self.result.steps = progress.step
        return self.result

    def between_steps(self, step: int, last_saved: int) -> int:
        """Intermediate checkpoint and validation, then the callbacks; returns the last saved step."""
        run = self.cfg.run
        if run.save_every and step % run.save_every == 0 and step < self.max_steps:
            self.save(step)
            last_saved = step
        if run.eval_every and step % run.eval_every == 0 and step < self.max_steps:
            self.validate(step)
        for cb in self.callbacks:
            cb(step)
        return last_saved

    def stop_if_asked(self, step: int, last_saved: int) -> None:
        """A signal on any process: every process saves this step (unless just saved) and the run ends."""
        signum = self.stop.agreed(self.acc)
        if signum:
            if last_saved != step:
                self.save(step)
            raise self.stop.stopped(signum, step, self.run_dir / CHECKPOINTS / checkpoint_name(step), self.logger,
                                    tqdm.write if self.main else None)

    def finish(self, last_saved: int) -> None:
        """The end: a final checkpoint (to extend the run later), validation, then the policy directory."""
        step = self.progress.step
        if last_saved != step:
            self.save(step)
        self.validate(step)
        if self.main:
            self.acc.unwrap_model(self.model).save_pretrained(
                self.result.policy_dir, metadata={"training_seed": self.cfg.seed, "training_steps": step})
            self.acc.print(f"[finetune] policy saved to {self.result.policy_dir}")
        self.acc.wait_for_everyone()
