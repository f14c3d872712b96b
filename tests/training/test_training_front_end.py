"""``vla-finetune --launch CONFIG``: the refusals are met before any launcher (one line, exit 2), a launch
runs as ``accelerate launch`` would, and a refusal the processes still meet (the run directory taken after
the front-end's check) is one line too (``front_end.QUIET_LAUNCHER`` in the launcher's environment).

The launches are real (the launcher, torchrun, two gloo CPU processes), so these tests are slow-ish.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest
import yaml

from vla_lie_head.cli import finetune, front_end
from vla_lie_head.training import read_metrics
from vla_lie_head.utils.lock import PathLock

from .conftest import REPO, fast_overrides
from .test_training_launch_output import _env

TWO_PROC = REPO / "configs" / "accelerate" / "cpu_2proc.yaml"


def _two_proc_config(tmp_path, port: int):
    """The README's 2-process config with its own port (tests may run beside other launches)."""
    cfg = yaml.safe_load(TWO_PROC.read_text())
    path = tmp_path / f"cpu_2proc_{port}.yaml"
    path.write_text(yaml.safe_dump({**cfg, "main_process_port": port}))
    return path


def _front_end(config, args, env=None, timeout=600) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "scripts/finetune.py", "--launch", str(config), "--head", "l1", *args]
    return subprocess.run(cmd, cwd=REPO, env=env or _env(), capture_output=True, text=True, timeout=timeout)


def _lines(done: subprocess.CompletedProcess) -> list[str]:
    return [ln for ln in (done.stdout + done.stderr).splitlines() if ln.strip()]


def test_the_arguments_passed_on_and_the_launcher_environment():
    assert front_end.without_launch(["--launch", "c.yaml", "--head", "l1", "--launch=d.yaml", "--la", "e",
                                     "optim.lr=1"]) == ["--head", "l1", "optim.lr=1"]
    assert front_end.without_launch(["--head", "l1", "--", "--launch"]) == ["--head", "l1", "--", "--launch"]
    cmd = front_end.launch_command("c.yaml", ["--head", "l1"])
    assert cmd[1:] == ["launch", "--config_file", "c.yaml", "-m", "vla_lie_head.cli.finetune", "--head", "l1"]
    quiet = {"LOGLEVEL": "ERROR", "TORCH_LOGS": "-torch.distributed.elastic.multiprocessing.api"}
    assert front_end.launch_env({"A": "1"}) == {"A": "1", **quiet}
    assert front_end.launch_env({"LOGLEVEL": "INFO"}) == {**quiet, "LOGLEVEL": "INFO"}  # the user's choice wins


def test_a_missing_or_malformed_accelerate_config_is_one_line_naming_the_file(tmp_path, capsys):
    missing, bad = tmp_path / "missing.yaml", tmp_path / "bad.yaml"
    bad.write_text("distributed_type: MULTI_GPU\nnum_procs: 2\n")
    for path, why in ((missing, "no such accelerate config file"), (bad, "not an accelerate config file")):
        assert finetune.main(["--launch", str(path), "--head", "l1"]) == 2
        out = capsys.readouterr()
        assert out.out == "" and out.err.count("\n") == 1, out
        assert out.err.startswith(f"finetune: error: --launch {path}: {why}"), out.err
    assert "num_procs" in out.err
    assert finetune.main(["--launch", str(TWO_PROC), "--print-config"]) == 2
    assert capsys.readouterr().err.startswith("finetune: error: --launch starts a training run")


@pytest.mark.slow
def test_a_refused_front_end_launch_prints_only_the_refusal_and_starts_no_launcher(demo_dir, tmp_path):
    run_dir = tmp_path / "l1-seed7"
    # LOGLEVEL=INFO (the user's, kept): a launcher, had one started, would print torchrun's INFO lines
    with PathLock(run_dir / ".lock", "run directory"):
        done = _front_end(_two_proc_config(tmp_path, 29543), fast_overrides(demo_dir, tmp_path, 2),
                          env={**_env(), "LOGLEVEL": "INFO"})
    lines = _lines(done)
    assert len(lines) == 1 and lines[0].startswith(f"finetune: error: run directory {run_dir} is in use"), lines
    assert done.returncode == 2  # a refusal met under a launcher ends with 143 (launch.end_launch_quietly)


@pytest.mark.slow
def test_a_front_end_two_process_run_completes_and_a_second_one_is_refused(demo_dir, tmp_path):
    config, args = _two_proc_config(tmp_path, 29545), fast_overrides(demo_dir, tmp_path, 2)
    done = _front_end(config, args)
    assert done.returncode == 0, (done.stdout[-3000:], done.stderr[-3000:])
    assert "processes=2" in done.stdout and "policy directory:" in done.stdout, done.stdout[-3000:]
    assert "Traceback" not in done.stderr and "were not passed" not in done.stderr, done.stderr[-3000:]
    run_dir = tmp_path / "l1-seed7"
    assert (run_dir / "train_config.yaml").is_file() and (run_dir / "policy" / "config.json").is_file()
    assert list((run_dir / "checkpoints").glob("step_*/checkpoint.json"))
    assert [r["step"] for r in read_metrics(run_dir) if r["split"] == "train"] == [1, 2]
    again = _front_end(config, args)  # the same run again, without --resume: finished work, refused here
    lines = _lines(again)
    assert len(lines) == 1 and "already holds checkpoints; pass --resume" in lines[0], lines
    assert again.returncode == 2


@pytest.mark.slow
def test_the_launch_the_front_end_starts_prints_only_a_refusal_its_processes_meet(demo_dir, tmp_path):
    """The race: the run directory taken between the front-end's check and the processes' start. This runs
    the very command and environment the front-end starts, with the directory already taken."""
    run_dir = tmp_path / "l1-seed7"
    args = ["--head", "l1", *fast_overrides(demo_dir, tmp_path, 2)]
    cmd = front_end.launch_command(str(_two_proc_config(tmp_path, 29547)), args)
    with PathLock(run_dir / ".lock", "run directory"):
        done = subprocess.run(cmd, cwd=REPO, env=front_end.launch_env(_env()), capture_output=True, text=True,
                              timeout=600)
    lines = _lines(done)
    assert len(lines) == 1 and lines[0].startswith(f"finetune: error: run directory {run_dir} is in use"), lines
    assert done.returncode == 143


def _ranks_of(tag: str) -> list[int]:
    """Processes whose command line names ``tag`` (this test's own directory)."""
    found = []
    for entry in filter(str.isdigit, os.listdir("/proc")):
        try:
            with open(f"/proc/{entry}/cmdline", "rb") as fh:
                if tag.encode() in fh.read():
                    found.append(int(entry))
        except OSError:
            continue
    return found


@pytest.mark.slow
def test_sigterm_to_the_front_end_stops_the_launch(demo_dir, tmp_path):
    run_dir = tmp_path / "l1-seed7"
    cmd = [sys.executable, "scripts/finetune.py", "--launch", str(_two_proc_config(tmp_path, 29549)), "--head",
           "l1", *fast_overrides(demo_dir, tmp_path, 100000)]
    proc = subprocess.Popen(cmd, cwd=REPO, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 400
    while not any(r["split"] == "train" for r in read_metrics(run_dir)) and time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, (out[-2000:], err[-2000:])
    assert "Traceback" not in err, err[-3000:]
    time.sleep(1)
    assert _ranks_of(str(tmp_path)) == []  # the launcher and both processes are gone
    PathLock(run_dir / ".lock", "run directory").acquire().release()  # and the run directory is free
