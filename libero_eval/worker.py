"""A simulator worker process: owns one environment, runs episodes, asks the main process for actions.

One environment per process (a second render context in one process fails); the environment is
kept while consecutive episodes share a task. Messages (tuples through a ``multiprocessing`` pipe):

main -> worker: ``("episode", key, spec_dict, task_dict, options)``, ``("action", chunk)``,
``("abort", reason)``, ``("stop",)``.
worker -> main: ``("ready", pid)``, ``("obs", key, ObsRequest)``, ``("result", key, outcome_dict)``,
``("aborted", key)``, ``("error", key, traceback_text)``.
"""

from __future__ import annotations

import traceback
from typing import Any

from .env import EpisodeSpec, TaskEnv, run_episode
from .headless import prepare_process
from .suites import TaskInfo


class _Abort(Exception):
    pass


def worker_main(conn: Any, resolution: int, threads: int = 1) -> None:
    """Entry point of a spawned worker; returns on ``stop`` or when the pipe closes. ``threads``: its share
    of the cores (the environment variables of ``cpu_share`` were set when it started; torch's pool here)."""
    import os
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the main process's to handle (one line, not N tracebacks)

    import sys

    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(threads)
    prepare_process()
    env: TaskEnv | None = None
    conn.send(("ready", os.getpid()))
    try:
        while True:
            try:
                msg = conn.recv()
            except EOFError:
                return
            if msg[0] == "stop":
                return
            if msg[0] != "episode":  # a stale answer for an aborted episode
                continue
            _, key, spec_d, task_d, options = msg
            try:
                task = TaskInfo(**task_d)
                if env is None or env.task != task:
                    if env is not None:
                        env.close()
                        env = None
                    env = TaskEnv(task, resolution)
                gen = run_episode(env, EpisodeSpec(**spec_d), **options)
                request = next(gen)
                while True:
                    conn.send(("obs", key, request))
                    reply = conn.recv()
                    if reply[0] == "stop":
                        return
                    if reply[0] == "abort":
                        gen.close()
                        raise _Abort(reply[1])
                    request = gen.send(reply[1])
            except StopIteration as stop:
                conn.send(("result", key, stop.value.to_dict()))
            except _Abort:
                conn.send(("aborted", key))
            except Exception:  # the environment failed: report, and let the main process restart us
                conn.send(("error", key, traceback.format_exc(limit=8)))
                return
    finally:
        if env is not None:
            try:
                env.close()
            except Exception:
                pass
