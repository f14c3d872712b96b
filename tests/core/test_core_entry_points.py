"""The console commands: every ``[project.scripts]`` target imports and answers ``--help``; the scripts are
thin wrappers around the same ``main``; the evaluation's flags are overrides in the grammar of ``--set``."""

from __future__ import annotations

import ast
import importlib
import tomllib
from pathlib import Path

import pytest

from vla_lie_head.utils.config import apply_overrides, flag_override, parse_override

ROOT = Path(__file__).resolve().parents[2]
SCRIPTS = {  # script -> the command it wraps
    "finetune.py": "vla-finetune", "eval_libero.py": "vla-eval", "report.py": "vla-report",
    "run_experiment.py": "vla-experiment",
}


def _entry_points() -> dict[str, str]:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]


def _target(spec: str):
    module, _, attr = spec.partition(":")
    return getattr(importlib.import_module(module), attr)


@pytest.mark.parametrize("name", sorted(_entry_points()))
def test_every_console_script_imports_and_answers_help(name, capsys):
    main = _target(_entry_points()[name])
    with pytest.raises(SystemExit) as done:
        main(["--help"])
    assert done.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: {name} ") and "--help" in out


def test_the_four_commands_are_declared():
    assert set(SCRIPTS.values()) | {"vla-serve"} <= set(_entry_points())


@pytest.mark.parametrize("script", sorted(SCRIPTS))
def test_scripts_are_thin_wrappers_without_sys_path_edits(script):
    source = (ROOT / "scripts" / script).read_text()
    assert "sys.path" not in source
    tree = ast.parse(source)
    imports = [n for n in tree.body if isinstance(n, ast.ImportFrom)]
    module = _entry_points()[SCRIPTS[script]].partition(":")[0]
    assert [n.module for n in imports] == [module]  # the script only imports its command
    assert sum(isinstance(n, (ast.FunctionDef, ast.ClassDef)) for n in ast.walk(tree)) == 0


def test_the_override_grammar():
    assert parse_override("optim.lr=0.5")[:2] == (["optim", "lr"], 0.5)  # 1e-4: a string in YAML 1.1, made a float by the field check
    assert parse_override("seeds=[0, 1]")[1] == [0, 1]
    with pytest.raises(ValueError, match="key.sub=value"):
        parse_override("optim.lr")
    with pytest.raises(ValueError, match="not a dotted field name"):
        parse_override("optim..lr=1")
    with pytest.raises(ValueError, match="not valid YAML"):
        parse_override("seeds=[0, 1")
    assert flag_override("seeds", ["0", "1"]) == ["seeds=[0, 1]"]
    assert flag_override("out", "runs/my eval") == ['out="runs/my eval"']  # stays one string
    assert flag_override("video_episodes", ["3:0"]) == ['video_episodes=["3:0"]']  # not YAML 1.1's 180


def test_string_fields_keep_the_text_typed():
    from libero_eval.config import EvalJobConfig

    d = apply_overrides({}, ["shard=1/4", "out=2024", "video_episodes=[2, '3:1']", "workers=3"], EvalJobConfig)
    assert d == {"shard": "1/4", "out": "2024", "video_episodes": ["2", "3:1"], "workers": 3}


def test_eval_flags_map_through_the_grammar_and_set_wins():
    from libero_eval.cli.evaluate import build_config, job_overrides, parse_args

    a = parse_args(["--policy", "zero", "--name", "z", "--suite", "libero_10", "--seeds", "0", "1",
                    "--tasks", "0", "5", "--workers", "1", "--video-episodes", "3:0", "--no-progress",
                    "--set", "workers=3", "--set", "render_every_step=true"])
    assert "seeds=[0, 1]" in job_overrides(a) and job_overrides(a)[-1] == "render_every_step=true"
    cfg = build_config(a)
    assert cfg.seeds == [0, 1] and cfg.tasks == [0, 5] and cfg.workers == 3 and cfg.render_every_step
    assert cfg.suite == "libero_10" and cfg.video_episodes == ["3:0"] and cfg.progress is False
    assert cfg.policies[0].path == "zero" and cfg.policies[0].name == "z"
    with pytest.raises(ValueError, match=r"config field workers: expected an integer, got 'many'"):
        build_config(parse_args(["--workers", "many"]))
    with pytest.raises(KeyError, match=r"unknown field\(s\) \['worker_timeout'\]"):
        build_config(parse_args(["--set", "worker_timeout=3"]))


def test_eval_flags_apply_on_top_of_a_job_file(tmp_path):
    from libero_eval.cli.evaluate import build_config, parse_args

    job = tmp_path / "job.yaml"
    job.write_text("suite: [libero_10, libero_10_swap]\nseeds: [4]\nworkers: 5\npolicies: [random]\n")
    cfg = build_config(parse_args(["--config", str(job), "--seeds", "1", "2"]))
    assert cfg.suites == ["libero_10", "libero_10_swap"] and cfg.seeds == [1, 2] and cfg.workers == 5


def test_finetune_shorthands_are_overrides():
    from vla_lie_head.cli.finetune import overrides_of, parse_args

    a = parse_args(["--seed", "3", "--run-dir", "runs/x/2024", "--set", "optim.lr=1e-3", "seed=4"])
    assert overrides_of(a) == ["seed=3", "run.output_dir=runs/x", "run.run_name=2024", "optim.lr=1e-3", "seed=4"]


def test_experiment_overrides_are_typed():
    from vla_lie_head.experiment import load_experiment_config

    cfg = load_experiment_config(None, ["name=2024", "seeds=[3, 4]"])
    assert cfg.name == "2024" and cfg.seeds == [3, 4]
    with pytest.raises(ValueError, match="config field parallel_jobs: expected an integer"):
        load_experiment_config(None, ["parallel_jobs=two"])
