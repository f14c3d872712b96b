"""``vla-finetune --launch CONFIG ...``: ``accelerate launch`` with the refusals checked first, in one process.

Under plain ``accelerate launch`` with several processes a refused run prints its one-line reason and then
two torchrun log lines (``launch.py``): they come from the launcher process, which the ranks cannot
reach. This front-end runs before any launcher: it reads the accelerate config file (with accelerate's own
loader), builds the training config and runs the checks every process starts with
(``training.run_files.check_before_launch``: the run directory's lock, finished work, ``--resume``).
A refusal is its one line and exit 2, and no launcher starts. Otherwise it starts
``accelerate launch --config_file CONFIG -m vla_lie_head.cli.finetune <the other arguments>`` and exits
with that command's code (a signal's death as 128 + the signal, as a shell reports it).

* The launcher's environment silences torchrun's two lines, both warnings of the launcher process
  (``QUIET_LAUNCHER``; each variable only where it is not set already): "Received 15 death signal" is
  logged by an elastic logger whose level is ``LOGLEVEL``, "Sending process N closing signal SIGTERM" by
  ``torch.distributed.elastic.multiprocessing.api``, whose level follows ``TORCH_LOGS`` (``-module``: ERROR;
  that one module only, other ``torch.distributed`` warnings still show). So a refusal the processes
  still meet (the directory taken between the check and their start) is one line too; it ends with 143
  there, as under plain ``accelerate launch``.
* Signals: the launcher stays in the terminal's process group, so Ctrl-C (SIGINT) and a closed terminal
  (SIGHUP) reach it directly and the front-end only waits for it; SIGTERM to the front-end is passed on
  to the launcher, which stops its processes as it does on its own SIGTERM.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from collections.abc import Callable, Sequence

MODULE = "vla_lie_head.cli.finetune"
FLAG = "--launch"
QUIET_LAUNCHER = {"LOGLEVEL": "ERROR", "TORCH_LOGS": "-torch.distributed.elastic.multiprocessing.api"}


def without_launch(argv: Sequence[str]) -> list[str]:
    """``argv`` less ``--launch CONFIG`` / ``--launch=CONFIG`` (or argparse's abbreviation of it, ``--la``...)."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        token = argv[i]
        if token == "--":
            return out + list(argv[i:])
        name, eq, _ = token.partition("=")
        if len(name) >= 3 and FLAG.startswith(name):
            i += 1 if eq else 2
            continue
        out.append(token)
        i += 1
    return out


def accelerate_executable() -> str:
    """The ``accelerate`` command of this Python environment (else the one on ``PATH``)."""
    exe = shutil.which("accelerate", path=os.path.dirname(sys.executable)) or shutil.which("accelerate")
    if exe is None:
        raise FileNotFoundError(f"{FLAG}: the accelerate launcher is not installed (pip install accelerate)")
    return exe


def check_accelerate_config(path: str) -> None:
    """Refuse a missing file, or one ``accelerate launch`` would not read, naming the file."""
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{FLAG} {path}: no such accelerate config file (e.g. configs/accelerate/cpu_2proc.yaml)")
    from accelerate.commands.config.config_args import load_config_from_file

    try:
        load_config_from_file(path)
    except Exception as err:  # what its loader raises on a malformed file: YAML/JSON errors, unknown keys, ...
        raise ValueError(f"{FLAG} {path}: not an accelerate config file ({_one_line(err)})") from None


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split()) or type(err).__name__


def launch_command(config: str, args: Sequence[str]) -> list[str]:
    """The launcher's command line for ``args`` (the command's own arguments, ``--launch`` removed)."""
    return [accelerate_executable(), "launch", "--config_file", config, "-m", MODULE, *args]


def launch_env(environ: dict[str, str] | None = None) -> dict[str, str]:
    """The launcher's environment: this one, with each of ``QUIET_LAUNCHER`` that it does not set."""
    return {**QUIET_LAUNCHER, **(os.environ if environ is None else environ)}


def run_launcher(cmd: Sequence[str], env: dict[str, str]) -> int:
    """Start the launcher, pass SIGTERM on to it, wait for it; its exit code (128 + N for signal N)."""
    started: list[subprocess.Popen] = []

    def forward(signum: int, _frame) -> None:
        if started and started[0].poll() is None:
            started[0].send_signal(signum)

    def wait_only(_signum: int, _frame) -> None:  # the terminal sent it to the launcher as well
        pass

    # Python handlers, not SIG_IGN: the launcher starts with the default dispositions, not ignoring Ctrl-C
    handlers = {signal.SIGTERM: forward, signal.SIGINT: wait_only, signal.SIGHUP: wait_only}
    previous = {sig: signal.signal(sig, handler) for sig, handler in handlers.items()}
    try:
        started.append(subprocess.Popen(list(cmd), env=env))
        code = started[0].wait()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 128 - code if code < 0 else code


def launch(config: str, argv: Sequence[str], check: Callable[[], None]) -> int:
    """The front-end: the accelerate config, then ``check()`` (raises the command's refusals), then the launch."""
    check_accelerate_config(config)
    check()
    cmd = launch_command(config, without_launch(argv))
    sys.stdout.flush()
    return run_launcher(cmd, launch_env())
