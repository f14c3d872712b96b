"""Stopping a run on SIGTERM / SIGUSR1 with a checkpoint instead of losing every step since the last one.

SIGTERM is what Slurm (and ``kill``, and a container runtime) sends before it kills a job; SIGUSR1 is the
signal a Slurm job asks for ahead of its time limit (``--signal=USR1@90``). A handler only notes the signal:
the loop asks after every optimizer step, all processes agree on the answer (one all-reduce of one
number, so every rank stops after the same step and writes its part of the same checkpoint), and the run
then saves and ends with :class:`TrainingStopped`. The command exits ``128 + signal`` as a shell would
report the signal, and ``--resume`` continues from that very step.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable
from pathlib import Path
from types import FrameType

import torch

STOP_SIGNALS = (signal.SIGTERM, signal.SIGUSR1)


class TrainingStopped(Exception):
    """The run stopped on a signal after writing a checkpoint of its last finished step."""

    def __init__(self, signum: int, step: int, checkpoint: str):
        self.signum, self.step, self.checkpoint = signum, step, checkpoint
        super().__init__(f"stopped by {signal.Signals(signum).name} at step {step}; checkpoint {checkpoint} "
                         "written, continue with --resume")

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


class StopRequest:
    """Notes SIGTERM / SIGUSR1 while installed (main thread only; elsewhere it never stops the run)."""

    def __init__(self) -> None:
        self.signum = 0
        self._previous: dict[int, object] = {}

    def _note(self, signum: int, _frame: FrameType | None) -> None:
        self.signum = self.signum or signum  # the first signal names the stop; repeats change nothing

    def install(self) -> "StopRequest":
        if threading.current_thread() is threading.main_thread():
            self._previous = {s: signal.signal(s, self._note) for s in STOP_SIGNALS}
        return self

    def uninstall(self) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, handler)
        self._previous = {}

    def agreed(self, accelerator) -> int:
        """The signal any process has noted (0: none), the same on every process."""
        if accelerator.num_processes == 1:
            return self.signum
        flag = torch.tensor([self.signum], dtype=torch.int64, device=accelerator.device)
        return int(accelerator.gather(flag).max().item())  # the largest number noted anywhere

    @staticmethod
    def stopped(signum: int, step: int, checkpoint: Path, logger, say: Callable[[str], None] | None) -> TrainingStopped:
        """The stop, recorded in the metrics (cut again on resume: it follows the checkpoint) and said."""
        stopped = TrainingStopped(signum, step, str(checkpoint))
        logger.log(step, "stopped", {"signal": signum})
        if say is not None:
            say(f"[finetune] {stopped}")
        return stopped

    def __enter__(self) -> "StopRequest":
        return self.install()

    def __exit__(self, *exc) -> None:
        self.uninstall()

