"""Ending an ``accelerate launch`` on a refusal without the launcher's traceback.

The command has printed its one-line reason (a used or locked run directory, a bad config, a diverged
loss); exiting non-zero would make the launcher add its own report under it: ~10 lines of
``CalledProcessError`` traceback for one process, ~40 lines of torchrun failure table and traceback for
several. Both launchers stop quietly on SIGTERM instead (``accelerate launch`` then exits with 143 =
128 + SIGTERM), so under a launcher the command ends that way:

* one process (accelerate's simple launcher): SIGTERM to the launcher, which ends this process;
* several (torchrun): every rank meets the same refusal; ranks other than 0 exit cleanly, and rank 0,
  once they are gone, sends SIGTERM to torchrun. torchrun still logs two lines (that it received the
  signal, and that it passes it on to rank 0, which cannot exit first: torchrun would count that exit
  as the failure it reports). They are warnings of torch.distributed.elastic's loggers in the launcher
  process, out of the ranks' reach; ``front_end.QUIET_LAUNCHER`` in the launcher's environment silences
  them. ``vla-finetune --launch CONFIG`` (``front_end.py``) meets the refusals before any launcher starts
  and runs the launcher with that environment, so a refusal is one line there with any number of processes.

Outside a launcher (``python scripts/finetune.py``, ``vla-finetune``) nothing changes: exit code 2 (or 1).
"""

from __future__ import annotations

import os
import signal
import sys
import time

SIBLING_WAIT_S = 10.0


def _launcher() -> str | None:
    """``"torchrun"``, ``"accelerate"`` (its one-process launcher) or ``None`` (not launched)."""
    if "TORCHELASTIC_RUN_ID" in os.environ:
        return "torchrun"
    if "ACCELERATE_USE_CPU" not in os.environ:  # set by `accelerate launch` for the process it starts
        return None
    try:
        with open(f"/proc/{os.getppid()}/cmdline", "rb") as fh:
            parent = fh.read().split(b"\0")
    except OSError:
        return None
    is_accelerate = any(os.path.basename(a) == b"accelerate" for a in parent) and b"launch" in parent
    return "accelerate" if is_accelerate else None


def _exited(pid: str, state: str) -> bool:
    """A zombie whose threads are all gone (until then the launcher would still count it as running)."""
    try:
        return state == "Z" and len(os.listdir(f"/proc/{pid}/task")) <= 1
    except OSError:
        return True


def _live_siblings(parent: int, me: int) -> list[int]:
    """The launcher's other children that are still running."""
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit() or int(entry) == me:
            continue
        try:
            with open(f"/proc/{entry}/stat") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == parent and not _exited(entry, fields[0]):
            out.append(int(entry))
    return out


def end_launch_quietly(code: int) -> None:
    """Under ``accelerate launch``, end this process as described above; elsewhere return at once."""
    launcher = _launcher() if os.path.isdir("/proc") else None
    if launcher is None:
        return
    sys.stdout.flush()
    sys.stderr.flush()
    parent = os.getppid()
    if launcher == "torchrun":
        if os.environ.get("LOCAL_RANK", "0") != "0":
            os._exit(0)
        deadline = time.monotonic() + SIBLING_WAIT_S
        while _live_siblings(parent, os.getpid()) and time.monotonic() < deadline:
            time.sleep(0.05)
    os.kill(parent, signal.SIGTERM)
    time.sleep(SIBLING_WAIT_S)  # the launcher ends this process as it shuts down
    os._exit(code)
