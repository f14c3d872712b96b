"""Each simulator worker starts with its share of the cores for llvmpipe, OpenMP and BLAS threads."""

from __future__ import annotations

import os
import time
from pathlib import Path

from libero_eval import cpu_share
from libero_eval.runner import RunnerOptions, WorkerPool


def test_the_share_comes_from_the_usable_cores_and_slurm_and_a_user_setting_wins(monkeypatch):
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(64)))
    monkeypatch.delenv("SLURM_CPUS_PER_TASK", raising=False)
    assert cpu_share.usable_cores() == 64 and cpu_share.threads_per_worker(16) == 4
    assert cpu_share.threads_per_worker(100) == 1 and cpu_share.threads_per_worker(16, override=2) == 2
    monkeypatch.setenv("SLURM_CPUS_PER_TASK", "8")  # the allocation, not the node
    assert cpu_share.threads_per_worker(4) == 2
    env = cpu_share.worker_thread_env(2, {"LP_NUM_THREADS": "3"})
    assert "LP_NUM_THREADS" not in env and env["OMP_NUM_THREADS"] == "2" and set(env) < set(cpu_share.THREAD_VARS)


def _environ(pid: int, wait_s: float = 60.0) -> dict[str, str]:
    """A worker's environment. Under load /proc/<pid>/environ was seen to read empty while the pool's workers
    were still starting, so it is read again (up to ``wait_s``) until it holds something."""
    deadline = time.monotonic() + wait_s
    while True:
        raw = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
        env = dict(item.decode().split("=", 1) for item in raw if b"=" in item)
        if env or time.monotonic() > deadline:
            return env
        time.sleep(0.1)


def test_pool_workers_get_the_variables_and_this_process_keeps_its_own(monkeypatch):
    for var in cpu_share.THREAD_VARS:
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setattr(cpu_share, "usable_cores", lambda: 6)
    pool = WorkerPool(RunnerOptions(workers=2))
    try:
        for pid in pool.pids:
            env = _environ(pid)
            assert all(env.get(var) == "3" for var in cpu_share.THREAD_VARS), env
    finally:
        pool.close()
    assert not any(var in os.environ for var in cpu_share.THREAD_VARS)
