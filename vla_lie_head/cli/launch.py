"""Ending a multi-process ``accelerate launch`` on a refusal without torchrun's failure report.

Every rank of a launch meets the same refusal (a used or locked run directory, a bad config) and rank 0
has printed it in one line. Exiting non-zero would make torchrun print ~40 lines (a traceback of the
launcher and a failure table) under that line. Instead the other ranks exit cleanly, and rank 0, once
they are gone, asks the launcher to stop with SIGTERM: torchrun then shuts down without a traceback and
``accelerate launch`` exits with 143 (128 + SIGTERM). What remains is torchrun's own one-line notice
that it received the signal.
"""

from __future__ import annotations

import os
import signal
import sys
import time

SIBLING_WAIT_S = 10.0


def _under_torchrun() -> bool:
    return "TORCHELASTIC_RUN_ID" in os.environ and int(os.environ.get("LOCAL_WORLD_SIZE", "1")) > 1


def _live_siblings(parent: int, me: int) -> list[int]:
    """The launcher's other children that are still running (not yet exited, zombies excluded)."""
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit() or int(entry) == me:
            continue
        try:
            with open(f"/proc/{entry}/stat") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == parent and fields[0] != "Z":
            out.append(int(entry))
    return out


def refuse_quietly() -> None:
    """Under a multi-process torchrun launch, end this rank as described above; elsewhere do nothing."""
    if not _under_torchrun() or not os.path.isdir("/proc"):
        return
    sys.stdout.flush()
    sys.stderr.flush()
    if os.environ.get("LOCAL_RANK", "0") != "0":
        os._exit(0)
    parent, me = os.getppid(), os.getpid()
    deadline = time.monotonic() + SIBLING_WAIT_S
    while _live_siblings(parent, me) and time.monotonic() < deadline:
        time.sleep(0.05)
    os.kill(parent, signal.SIGTERM)
    time.sleep(SIBLING_WAIT_S)  # the launcher ends this process as it shuts down
    os._exit(2)
