"""The first hour with the commands: --help at once (no torch imported) with the defaults shown, LeRobot's
flag names as aliases, and one line instead of a traceback for Ctrl-C, a taken port, an unservable policy."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
COMMANDS = ["vla_lie_head.cli.finetune", "vla_lie_head.cli.experiment", "libero_eval.cli.evaluate",
            "libero_eval.cli.report", "libero_eval.remote.cli"]


@pytest.mark.parametrize("module", COMMANDS)
def test_help_imports_no_torch(module):
    code = (f"import sys\nfrom {module} import main\ntry:\n    main(['--help'])\nexcept SystemExit as e:\n"
            f"    assert e.code == 0, e.code\nprint('torch imported:', 'torch' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().endswith("torch imported: False")
    assert "usage:" in r.stdout


def test_eval_help_shows_defaults_and_lerobot_names(capsys):
    from libero_eval.cli.evaluate import main

    with pytest.raises(SystemExit):
        main(["--help"])
    out = " ".join(capsys.readouterr().out.split())
    for text in ("--eval.n_episodes", "--output_dir", "--env.task", "--policy.path", "default: 50",
                 "default: libero_10", "--crashes", "default: failure"):
        assert text in out, text


def test_lerobot_eval_names_are_the_same_overrides():
    from libero_eval.cli.evaluate import job_overrides, parse_args

    lerobot = parse_args(["--policy.path", "zero", "--env.task", "libero_10", "--eval.n_episodes", "3",
                          "--eval.batch_size", "1", "--output_dir", "runs/x", "--seed", "4", "--policy.device", "cpu"])
    ours = parse_args(["--policy", "zero", "--suite", "libero_10", "--trials-per-task", "3", "--workers", "1",
                       "--out", "runs/x", "--seeds", "4", "--device", "cpu"])
    assert job_overrides(lerobot) == job_overrides(ours)


def test_lerobot_train_names_are_the_same_overrides():
    from vla_lie_head.cli.finetune import _config, parse_args

    lerobot = _config(parse_args(["--head", "l1", "--steps", "7", "--batch_size", "3", "--save_freq", "5",
                                  "--optimizer.lr=2e-4", "--output_dir", "runs/lerobot-style"]))
    ours = _config(parse_args(["--head", "l1", "--set", "optim.max_steps=7", "--set", "optim.batch_size=3",
                               "--set", "run.save_every=5", "--set", "optim.lr=2e-4", "--run-dir", "runs/lerobot-style"]))
    assert (lerobot.optim.max_steps, lerobot.optim.batch_size, lerobot.run.save_every, lerobot.optim.lr) == (7, 3, 5, 2e-4)
    assert lerobot.run_dir == ours.run_dir == Path("runs/lerobot-style") and lerobot == ours


def test_the_finetune_head_choices_are_the_registry():
    from vla_lie_head.cli.finetune import HEAD_NAMES
    from vla_lie_head.heads.registry import HEADS

    assert HEAD_NAMES == tuple(sorted(HEADS))


def test_ctrl_c_in_an_evaluation_is_one_line(monkeypatch, capsys, tmp_path):
    import libero_eval.evaluate as evaluate_module
    from libero_eval.cli.evaluate import main

    def interrupted(cfg):
        raise KeyboardInterrupt

    monkeypatch.setattr(evaluate_module, "evaluate", interrupted)
    rc = main(["--policy", "zero", "--out", str(tmp_path / "e"), "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 130 and "Traceback" not in err and "\n" not in err
    assert err == f"interrupted: the finished episodes are kept in {tmp_path / 'e' / 'episodes.jsonl'}; the same " \
                  "command resumes"


def test_serving_the_scripted_expert_is_refused_at_start(capsys):
    from libero_eval.remote.cli import main

    assert main(["scripted", "--port", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: vla-serve scripted: not servable: it reads the simulator's privileged state")
    assert "\n" not in err


def test_a_port_in_use_is_one_line(capsys):
    pytest.importorskip("websockets")
    from libero_eval.remote.cli import main

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen(1)
        port = taken.getsockname()[1]
        rc = main(["zero", "--port", str(port)])
    err = [line for line in capsys.readouterr().err.splitlines() if "error" in line]
    assert rc == 2 and len(err) == 1
    assert err[0].startswith(f"error: cannot listen on 127.0.0.1:{port}: ") and "--port 0 picks a free one" in err[0]


def test_no_tensorboard_notice_when_it_is_not_installed(tmp_path, capsys):
    pytest.importorskip("torch")
    try:
        import tensorboard  # noqa: F401
        pytest.skip("tensorboard is installed here")
    except ImportError:
        pass
    from vla_lie_head.training.metrics_log import MetricsLogger

    logger = MetricsLogger(tmp_path, enabled=True, tensorboard=True)
    logger.log(1, "train", {"loss": 1.0})
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err == ""
    assert (tmp_path / "metrics.jsonl").is_file()
