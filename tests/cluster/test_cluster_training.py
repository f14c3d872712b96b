"""``vla-finetune --cluster slurm`` on the real one-node Slurm: two tasks (each `accelerate launch` with one
CPU process, gloo) stand in for two nodes; SIGTERM mid-run, the job requeues itself and resumes."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time

import pytest
import torch
from safetensors.torch import load_file

from tests.training.conftest import fast_overrides
from vla_lie_head.training import latest_checkpoint, read_metrics

from .conftest import REPO

STEPS = 24
EXTRA = {"run.save_every": 1000, "run.log_sample_ids": True}


def _train_steps(run_dir) -> list[int]:
    return [r["step"] for r in read_metrics(run_dir) if r["split"] == "train"]


def _squeue(job_id: str) -> str:
    return subprocess.run(["squeue", "-h", "-j", job_id, "-o", "%T"], capture_output=True, text=True).stdout.strip()


def _wait(cond, what: str, timeout_s: float = 400) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.5)


@pytest.mark.slow
def test_a_two_task_job_sigtermed_requeues_resumes_and_ends_with_the_uninterrupted_weights(slurm, demo_dir, tmp_path):
    root = tmp_path / "slurm"
    run_dir = root / "lie-seed7"
    env = {**os.environ, "CUDA_VISIBLE_DEVICES": ""}
    cmd = [sys.executable, "scripts/finetune.py", "--cluster", "slurm", "--tasks-per-node", "2", "--poll-s", "1",
           "--time-min", "20", "--head", "lie", *fast_overrides(demo_dir, root, STEPS, **EXTRA)]
    parent = subprocess.Popen(cmd, cwd=REPO, env=env, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    _wait(lambda: len(_train_steps(run_dir)) >= 3 or parent.poll() is not None, "3 training steps")
    assert parent.poll() is None, parent.communicate()
    job_id = json.loads((run_dir / "slurm" / "job.json").read_text())["job_id"]
    subprocess.run(["scancel", "--signal=TERM", job_id], check=True)
    _wait(lambda: _squeue(job_id) == "PENDING", "the requeue")
    stopped_at = _train_steps(run_dir)[-1]
    assert latest_checkpoint(run_dir).name == f"step_{stopped_at:08d}"  # saved at the step it was at
    # Slurm holds a requeued job for about 2 minutes (its BeginTime); the test lets it start now
    subprocess.run(["scontrol", "update", f"JobId={job_id}", "StartTime=now"], check=True)
    out, err = parent.communicate(timeout=600)
    assert parent.returncode == 0, (out[-3000:], err[-3000:])
    logs = "".join(p.read_text() for p in (run_dir / "slurm" / job_id).glob("*_0_log.*"))
    assert f"stopped by SIGTERM at step {stopped_at}" in logs and "requeueing job" in logs
    assert 0 < stopped_at < STEPS
    assert _train_steps(run_dir) == list(range(1, STEPS + 1))  # one run: no step lost or repeated
    assert "processes=2" in logs

    # the same run uninterrupted: two processes on this machine (the launcher's torchrun, gloo)
    accelerate = shutil.which("accelerate", path=os.path.dirname(sys.executable)) or shutil.which("accelerate")
    ref_root = tmp_path / "ref"
    ref = subprocess.run([accelerate, "launch", "--multi_gpu", "--num_processes", "2", "--main_process_port", "29561",
                          "scripts/finetune.py", "--head", "lie", *fast_overrides(demo_dir, ref_root, STEPS, **EXTRA)],
                         cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    assert ref.returncode == 0, ref.stderr[-3000:]
    ref_dir = ref_root / "lie-seed7"
    assert [r["sample_ids"] for r in read_metrics(ref_dir) if r["split"] == "train"] == [
        r["sample_ids"] for r in read_metrics(run_dir) if r["split"] == "train"]
    w_ref = load_file(str(latest_checkpoint(ref_dir) / "model.safetensors"))
    w_job = load_file(str(latest_checkpoint(run_dir) / "model.safetensors"))
    assert w_ref.keys() == w_job.keys() and len(w_ref) > 0
    for k in w_ref:
        assert torch.equal(w_ref[k], w_job[k]), k
