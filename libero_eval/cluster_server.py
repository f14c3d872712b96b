"""``--serve-policy``: one policy-server job (``vla-serve``, on a GPU) that the CPU simulation shards reach.

The server job binds ``0.0.0.0`` on a port derived from its job id and runs until the shards have ended,
then the command cancels it (SIGTERM: ``vla-serve`` answers what it holds and exits 0). The shards are
submitted only once its log says ``ready``; they evaluate ``ws://<its node>:<port>``, so their records
carry the labels the server announces, as with any ``--policy ws://``.
"""

from __future__ import annotations

import re
import socket
import subprocess
import time
from pathlib import Path
from typing import Any

from vla_lie_head.cluster.config import ClusterConfig
from vla_lie_head.cluster.slurm import job_states, make_executor

_READY = re.compile(r"vla-serve: ready on ws://[^:]+:(\d+)")


def port_for(job_id: str) -> int:
    return 30000 + int(str(job_id).split("_")[0]) % 20000


def serve_job(entry: Any, device: str) -> int:
    """What the server job runs: ``vla-serve POLICY --host 0.0.0.0 --port <from the job id>`` and its labels."""
    import os

    from .remote.cli import main

    job_id = os.environ.get("SLURM_JOB_ID", "0")
    print(f"[cluster] policy server on {socket.gethostname()}", flush=True)
    labels = [arg for flag, value in (("--name", entry.name), ("--group", entry.group),
                                      ("--training-seed", entry.training_seed)) if value is not None
              for arg in (flag, str(value))]
    return main([entry.path, "--host", "0.0.0.0", "--port", str(port_for(job_id)), "--device", device, *labels])


def start_server(cc: ClusterConfig, entry: Any, device: str, folder: Path, name: str, say=print) -> tuple[Any, str]:
    """Submit the server job and wait until it serves; returns the job and its ``ws://`` address."""
    ex = make_executor(cc, folder, f"{name}-server", cpus_per_task=4, gpus=cc.serve_gpus)
    if cc.serve_partition:
        ex.update_parameters(slurm_partition=cc.serve_partition)
    job = ex.submit(serve_job, entry, device)
    say(f"[cluster] policy server job {job.job_id} submitted; logs in {folder / job.job_id}")
    while True:
        (state,) = job_states([job])
        if state.state in ("finished", "failed"):
            raise RuntimeError(f"the policy server job {job.job_id} ended before serving: {state.detail} "
                               f"(log: {state.log})")
        log = job.paths.stderr.read_text(errors="replace") if job.paths.stderr.exists() else ""
        ready = _READY.search(log)
        if ready:
            host = _node_of(job.job_id)
            address = f"ws://{host}:{ready.group(1)}"
            say(f"[cluster] policy server ready at {address}")
            return job, address
        time.sleep(cc.poll_s)


def _node_of(job_id: str) -> str:
    out = subprocess.run(["squeue", "-h", "-j", job_id, "-o", "%N"], capture_output=True, text=True, timeout=60)
    node = out.stdout.strip()
    if not node:
        raise RuntimeError(f"the policy server job {job_id} has no node (squeue: {out.stderr.strip()})")
    return node


def stop_server(job: Any) -> None:
    """SIGTERM to the server job (it exits 0 after answering what it holds)."""
    subprocess.run(["scancel", "--signal=TERM", job.job_id], check=False, timeout=60)
