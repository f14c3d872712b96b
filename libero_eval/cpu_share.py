"""Each simulator worker's share of the cores, for the threads its libraries start on their own.

Mesa's llvmpipe (the software renderer behind ``MUJOCO_GL=egl`` / ``osmesa`` on a CPU machine) starts one
rendering thread per core in *every* process, and so do OpenMP/BLAS and torch: N workers on N cores would
run N x N threads. Measured on 2 idle cores (``bench_eval.py --workers 1 2``, zero policy): 2 workers gave
1.52x the steps/s of one with the defaults and 2.00x with ``LP_NUM_THREADS=1``. So every worker starts with
these variables set to ``usable cores // workers`` (at least 1), from the cores this process may run on
(its CPU affinity, which a Slurm allocation sets, and ``SLURM_CPUS_PER_TASK``), unless the user set them.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

# llvmpipe's threads; OpenMP (torch's intra-op pool, MuJoCo's plugins); the BLAS libraries under numpy
THREAD_VARS = ("LP_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


def usable_cores() -> int:
    """The cores this process may use: its affinity mask, capped by Slurm's CPUs per task when set."""
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cores = os.cpu_count() or 1
    slurm = os.environ.get("SLURM_CPUS_PER_TASK", "")
    if slurm.isdigit() and int(slurm) > 0:
        cores = min(cores, int(slurm))
    return max(1, cores)


def threads_per_worker(workers: int, override: int | None = None) -> int:
    return override if override is not None else max(1, usable_cores() // max(1, workers))


def worker_thread_env(threads: int, environ: dict[str, str] | None = None) -> dict[str, str]:
    """The variables a worker starts with: ``threads`` for each one the user has not set."""
    environ = os.environ if environ is None else environ
    return {var: str(threads) for var in THREAD_VARS if var not in environ}


@contextlib.contextmanager
def worker_environment(threads: int) -> Iterator[dict[str, str]]:
    """Set the variables while a worker process starts (a spawned child copies the environment then);
    this process's own environment is restored afterwards. Yields what the worker gets."""
    added = worker_thread_env(threads)
    os.environ.update(added)
    try:
        yield {var: os.environ[var] for var in THREAD_VARS}
    finally:
        for var in added:
            os.environ.pop(var, None)
