"""SIGUSR1 and SIGTERM to a running ``vla-finetune``: a checkpoint of the step it was at, exit 128 + signal,
and ``--resume`` ends with bitwise the weights of an uninterrupted run (the real command, one process)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest
import torch
from safetensors.torch import load_file

from vla_lie_head.training import latest_checkpoint, list_checkpoints, read_metrics, train

from .conftest import REPO, fast_config, fast_overrides

STEPS = 60
EXTRA = {"run.save_every": 1000, "optim.grad_accumulation_steps": 2}  # no checkpoint before the end but the stops'


def _train_steps(run_dir) -> list[int]:
    return [r["step"] for r in read_metrics(run_dir) if r["split"] == "train"]


def _start(demo_dir, root, resume: bool) -> subprocess.Popen:
    cmd = [sys.executable, "scripts/finetune.py", "--head", "lie", *fast_overrides(demo_dir, root, STEPS, **EXTRA)]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "CUDA_VISIBLE_DEVICES": "", "PYTHONPATH": str(REPO)}
    return subprocess.Popen(cmd + (["--resume"] if resume else []), cwd=REPO, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _stop_after(proc: subprocess.Popen, run_dir, at_least: int, signum: int) -> tuple[str, str]:
    deadline = time.monotonic() + 300
    while len(_train_steps(run_dir)) < at_least:
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.05)
    proc.send_signal(signum)
    return proc.communicate(timeout=120)


@pytest.mark.slow
def test_sigusr1_and_sigterm_checkpoint_the_current_step_and_resume_gives_the_uninterrupted_weights(demo_dir, tmp_path):
    root = tmp_path / "stopped"
    run_dir = root / "lie-seed7"
    stops = []
    for signum, resume in ((signal.SIGUSR1, False), (signal.SIGTERM, True)):
        proc = _start(demo_dir, root, resume)
        out, err = _stop_after(proc, run_dir, len(_train_steps(run_dir)) + 3, signum)
        assert proc.returncode == 128 + signum, (out[-2000:], err[-3000:])
        assert "Traceback" not in err, err[-3000:]
        step = _train_steps(run_dir)[-1]
        assert 0 < step < STEPS
        assert latest_checkpoint(run_dir).name == f"step_{step:08d}"  # the step it was at, not an older one
        assert f"stopped by {signal.Signals(signum).name} at step {step}" in out + err
        stops.append(step)
    assert stops[0] < stops[1]
    proc = _start(demo_dir, root, resume=True)
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err[-3000:]
    assert _train_steps(run_dir) == list(range(1, STEPS + 1))  # one uninterrupted run, no step lost or repeated

    ref = train(fast_config(demo_dir, tmp_path / "ref", "lie", STEPS, **EXTRA))
    assert [p.name for p in list_checkpoints(run_dir)][-1] == latest_checkpoint(ref.run_dir).name
    w_ref = load_file(str(latest_checkpoint(ref.run_dir) / "model.safetensors"))
    w_res = load_file(str(latest_checkpoint(run_dir) / "model.safetensors"))
    assert w_ref.keys() == w_res.keys() and len(w_ref) > 0
    for k in w_ref:
        assert torch.equal(w_ref[k], w_res[k]), k
