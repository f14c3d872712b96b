"""Ending an ``accelerate launch`` on a refusal without the launcher's traceback.

The command has printed its one-line reason (a used or locked run directory, a bad config, a diverged
loss); exiting non-zero would make the launcher add its own report under it: ~10 lines of
``CalledProcessError`` traceback for one process, ~40 lines of torchrun failure table and traceback for
several. Both launchers stop quietly on SIGTERM instead (``accelerate launch`` then exits with 143 =
128 + SIGTERM), so under a launcher the command ends that way:

* one process (accelerate's simple launcher): SIGTERM to the launcher, which ends this process. Newer
  launchers (accelerate >= 1.16) tee this process's stderr through a pipe: a SIGTERM that lands between the
  launcher's read of the refusal and its write would lose the line. So this process first waits until the
  pipe is empty and the launcher blocks in its next read of it (``/proc/<launcher>/wchan``), i.e. it has
  written everything it read, and only then sends the signal;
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
import struct
import sys
import time

SIBLING_WAIT_S = 10.0
HANDOVER_WAIT_S = 5.0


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


def _wchan(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/wchan") as fh:
            return fh.read().strip()
    except OSError:
        return ""


def _tee_pipe(launcher_pid: int) -> bool:
    """Whether this process's stderr is a pipe that the launcher itself holds (it tees it)."""
    try:
        mine = os.readlink("/proc/self/fd/2")
        if not mine.startswith("pipe:"):
            return False
        return any(os.readlink(f"/proc/{launcher_pid}/fd/{fd}") == mine for fd in os.listdir(f"/proc/{launcher_pid}/fd"))
    except OSError:
        return False


def _pending(fd: int) -> int:
    import fcntl
    import termios

    return struct.unpack("i", fcntl.ioctl(fd, termios.FIONREAD, b"\0" * 4))[0]


def _hand_over_stderr(launcher_pid: int) -> None:
    """Wait until a launcher that tees stderr has copied all of it: the pipe is empty (it has read it) and
    the launcher blocks in its next read of the pipe (so it has written what it read)."""
    if not _tee_pipe(launcher_pid):
        return
    deadline = time.monotonic() + HANDOVER_WAIT_S
    while time.monotonic() < deadline:
        try:
            if _pending(2) == 0 and _wchan(launcher_pid) in ("anon_pipe_read", "pipe_read", "pipe_wait"):
                return
        except OSError:
            return
        time.sleep(0.005)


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
    else:
        _hand_over_stderr(parent)
    os.kill(parent, signal.SIGTERM)
    time.sleep(SIBLING_WAIT_S)  # the launcher ends this process as it shuts down
    os._exit(code)
