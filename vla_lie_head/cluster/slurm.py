"""``submitit`` executors from a :class:`ClusterConfig`, and the state of submitted jobs read from Slurm.

The states come from ``squeue`` and from the result files that submitit writes, not from ``sacct``:
``sacct`` needs Slurm's accounting database, which many clusters (and the CI's one-node cluster) lack.
A job is *finished* once its result file holds a result, *failed* once it holds an error or the job has
left the queue without one (cancelled, timed out, its node lost), else *pending* or *running*.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .config import ClusterConfig

LOG_DIR = "slurm"  # inside a job's output directory: submitit's pickles and each task's stdout/stderr
RUNNING = ("RUNNING", "COMPLETING", "CONFIGURING", "STOPPED", "SUSPENDED")


def require_submitit():
    """The ``submitit`` module, or a one-line refusal saying how to install it and whether Slurm is here."""
    try:
        import submitit
    except ImportError:
        raise ValueError("--cluster slurm needs submitit: pip install -e '.[cluster]'") from None
    if shutil.which("sbatch") is None:
        raise ValueError("--cluster slurm: no sbatch on this machine (run it where Slurm is, e.g. a login node)")
    return submitit


def make_executor(cc: ClusterConfig, folder: Path, name: str, *, cpus_per_task: int, gpus: int | None = None,
                  nodes: int = 1, tasks_per_node: int = 1):
    """A Slurm executor writing its logs to ``folder/%j``; ``gpus`` per node (default ``cc.gpus_per_task``)."""
    submitit = require_submitit()
    ex = submitit.AutoExecutor(folder=str(folder / "%j"), cluster="slurm")
    params: dict[str, Any] = {
        "name": name, "timeout_min": cc.time_min, "cpus_per_task": cc.cpus_per_task or cpus_per_task,
        "nodes": nodes, "tasks_per_node": tasks_per_node, "slurm_array_parallelism": cc.array_parallelism,
    }
    gpus = cc.gpus_per_task if gpus is None else gpus
    if gpus:
        params["gpus_per_node"] = gpus
    if cc.partition:
        params["slurm_partition"] = cc.partition
    if cc.mem_gb is not None:
        params["mem_gb"] = cc.mem_gb
    if cc.slurm_parameters:
        params["slurm_additional_parameters"] = dict(cc.slurm_parameters)
    if cc.setup:
        params["slurm_setup"] = list(cc.setup)
    ex.update_parameters(**params)
    return ex


def queue_states(job_ids: list[str]) -> dict[str, str]:
    """Slurm's state of each job still in the queue (array tasks one by one: ``12_3``)."""
    parents = sorted({j.split("_")[0] for j in job_ids})
    if not parents:
        return {}
    cmd = ["squeue", "-h", "-r", "-o", "%i %T", "-j", ",".join(parents)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    if proc.returncode != 0 and "Invalid job id" not in proc.stderr:
        raise RuntimeError(f"{' '.join(cmd)} failed: {proc.stderr.strip()}")
    out = {}
    for line in proc.stdout.splitlines():
        parts = line.split()
        if len(parts) == 2:
            out[parts[0]] = parts[1]
    return out


@dataclass
class JobState:
    job_id: str
    state: str  # "pending" | "running" | "finished" | "failed"
    detail: str = ""  # the failure's reason, or the job's result (finished)
    log: str = ""  # the task's stderr file


def job_states(jobs: list[Any]) -> list[JobState]:
    """The state of each submitit job (one ``squeue`` call for all of them)."""
    queued = queue_states([j.job_id for j in jobs])
    out = []
    for job in jobs:
        log = str(job.paths.stderr)
        if job.paths.result_pickle.exists():  # task 0's outcome (submitit's result() waits on sacct)
            kind, value = read_result(job)
            if kind == "success":
                out.append(JobState(job.job_id, "finished", json.dumps(value, default=str), log))
            else:  # the job raised: submitit stored its traceback
                last = [ln for ln in str(value).strip().splitlines() if ln.strip()]
                out.append(JobState(job.job_id, "failed", last[-1] if last else "error", log))
            continue
        state = queued.get(job.job_id)
        if state is None:
            out.append(JobState(job.job_id, "failed", "ended without a result (cancelled, timed out or killed)", log))
        elif state == "PENDING":
            out.append(JobState(job.job_id, "pending", "", log))
        else:
            out.append(JobState(job.job_id, "running", state.lower(), log))
    return out


def read_result(job: Any) -> tuple[str, Any]:
    """``("success", value)`` or ``("error", traceback text)`` from task 0's result file."""
    from submitit.core.utils import pickle_load

    outcome = pickle_load(job.paths.result_pickle)
    return str(outcome[0]), outcome[1]


def count_states(states: list[JobState]) -> str:
    """``2 finished, 1 running, 0 failed, 3 pending``."""
    c = Counter(s.state for s in states)
    return ", ".join(f"{c.get(k, 0)} {k}" for k in ("finished", "running", "failed", "pending"))


def attach(folder: Path, job_id: str):
    """A submitit job object for a job submitted earlier (by id) whose logs are in ``folder/%j``."""
    submitit = require_submitit()
    return submitit.SlurmJob(folder=str(folder / "%j"), job_id=job_id)
