"""What a user sees from ``accelerate launch``: no "values were not passed" notice with the project's
config files, and a refused 2-process launch prints its one-line reason and no torchrun report.

Real launches (the launcher, torchrun, two gloo CPU processes), so both tests are slow-ish (~10-40 s).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import pytest

from vla_lie_head.utils.lock import PathLock

from .conftest import REPO, fast_overrides

NOTICE = "were not passed to `accelerate launch`"


def _accelerate() -> str:
    exe = shutil.which("accelerate", path=os.path.dirname(sys.executable)) or shutil.which("accelerate")
    assert exe, "the accelerate launcher is not installed"
    return exe


def _env() -> dict[str, str]:
    return {**os.environ, "OMP_NUM_THREADS": "1", "CUDA_VISIBLE_DEVICES": ""}


def test_the_readme_launch_configs_print_no_notice():
    for config in ("configs/accelerate/local.yaml", "configs/accelerate/cpu_2proc.yaml"):
        done = subprocess.run([_accelerate(), "launch", "--config_file", config, "scripts/finetune.py", "--head",
                               "l1", "--print-config"], cwd=REPO, env=_env(), capture_output=True, text=True,
                              timeout=300)
        assert done.returncode == 0, done.stderr[-3000:]
        assert NOTICE not in done.stderr and done.stderr.strip() == "", (config, done.stderr[-3000:])
        assert "policy:" in done.stdout


def test_a_launch_without_a_config_file_shows_the_notice_it_avoids():
    """The control: the same command without ``--config_file`` does print the notice (accelerate's own)."""
    done = subprocess.run([_accelerate(), "launch", "scripts/finetune.py", "--head", "l1", "--print-config"],
                          cwd=REPO, env={**_env(), "HF_HOME": str(REPO / "nonexistent-hf-home")},
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0 and NOTICE in done.stderr


def test_a_refused_one_process_launch_prints_only_the_refusal():
    # three times: accelerate >= 1.16 tees the process's stderr, and a SIGTERM sent before the launcher had
    # written the line lost it in about half the launches (launch._hand_over_stderr)
    for _ in range(3):
        done = subprocess.run([_accelerate(), "launch", "--config_file", "configs/accelerate/local.yaml",
                               "scripts/finetune.py", "--head", "l1", "--set", "optim.lr=abc"], cwd=REPO, env=_env(),
                              capture_output=True, text=True, timeout=300)
        lines = [ln for ln in (done.stdout + done.stderr).splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("finetune: error: config field optim.lr"), lines
        assert done.returncode == 143  # the launcher stopped by SIGTERM (see vla_lie_head/cli/launch.py)


@pytest.mark.slow
def test_a_refused_two_process_launch_prints_only_the_refusal(demo_dir, tmp_path):
    run_dir = tmp_path / "l1-seed7"
    cmd = [_accelerate(), "launch", "--config_file", "configs/accelerate/cpu_2proc.yaml", "--main_process_port",
           "29533", "scripts/finetune.py", "--head", "l1", *fast_overrides(demo_dir, tmp_path, 2)]
    with PathLock(run_dir / ".lock", "run directory"):
        done = subprocess.run(cmd, cwd=REPO, env=_env(), capture_output=True, text=True, timeout=600)
    lines = [ln for ln in (done.stdout + done.stderr).splitlines() if ln.strip()]
    refusals = [ln for ln in lines if ln.startswith("finetune: error: run directory")]
    assert len(refusals) == 1 and "in use by another job" in refusals[0], lines
    assert done.returncode == 143
    text = "\n".join(lines)
    assert "Traceback" not in text and "ChildFailedError" not in text and "FAILED" not in text, text
    others = [ln for ln in lines if ln not in refusals]
    # all that remains: torchrun's own two log lines, that it received SIGTERM and passes it on to rank 0
    assert len(others) <= 2 and all("death signal" in ln or "closing signal" in ln for ln in others), others
