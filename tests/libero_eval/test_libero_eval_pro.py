"""LIBERO-PRO suites through the installed package: names, step limits, instructions, clear refusals."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("libero.libero")

from libero_eval.config import EvalJobConfig  # noqa: E402
from libero_eval.evaluate import build_specs, evaluate  # noqa: E402
from libero_eval.suites import PRO_PERTURBATIONS, max_steps_for, select_tasks, split_suite, suite_tasks  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
BASES = {"libero_spatial": 220, "libero_object": 280, "libero_goal": 300, "libero_10": 520}


@pytest.mark.parametrize("base", sorted(BASES))
def test_every_installed_pro_suite_keeps_its_base_step_limit(base):
    for pert in PRO_PERTURBATIONS:
        suite = f"{base}_{pert}"
        assert split_suite(suite) == (base, pert)
        assert max_steps_for(suite) == BASES[base]
        tasks = suite_tasks(suite)
        assert len(tasks) == 10 and all(Path(t.bddl_file).is_file() and t.num_init_states == 50 for t in tasks)


def test_pro_instruction_is_the_bddl_language():
    base, lan, task = (suite_tasks(s)[0] for s in ("libero_10", "libero_10_lan", "libero_10_task"))
    assert base.language == "put both the alphabet soup and the tomato sauce in the basket"
    assert lan.language == "place alphabet soup and tomato sauce into basket"  # reworded
    assert task.language == "put both the cream cheese and the tomato sauce in the basket"  # another task
    assert lan.name == base.name  # same file name: the benchmark's name-derived language would be the base one


def test_missing_pro_suite_lists_the_installed_ones():
    with pytest.raises(ValueError, match=r"LIBERO-PRO suite 'libero_90_swap' is not provided.*libero_10_swap"):
        select_tasks("libero_90_swap")
    with pytest.raises(ValueError, match="unknown suite 'libero_10_shuffle'.*perturbation in"):
        EvalJobConfig(suite="libero_10_shuffle")


def test_several_suites_each_with_its_own_step_limit():
    cfg = EvalJobConfig(suite=["libero_10", "libero_goal_swap", "libero_10"], trials_per_task=1, tasks=[0])
    assert cfg.suites == ["libero_10", "libero_goal_swap"]
    tasks = [t for s in cfg.suites for t in select_tasks(s, cfg.tasks)]
    specs = build_specs(cfg, tasks)
    assert [(s.suite, s.max_steps) for s, _ in specs] == [("libero_10", 520), ("libero_goal_swap", 300)]


def test_a_missing_pro_suite_loses_nothing_already_recorded(tmp_path):
    out = tmp_path / "eval"
    out.mkdir()
    old = {"policy_id": "zero", "eval_seed": 0, "suite": "libero_10", "task_id": 0, "trial": 0, "success": False,
           "error": None, "steps": 3}
    (out / "episodes.jsonl").write_text(json.dumps(old) + "\n")
    cfg = EvalJobConfig(policies=["zero"], suite=["libero_10", "libero_90_swap"], out=str(out), summary=False)
    with pytest.raises(ValueError, match="libero_90_swap"):
        evaluate(cfg)
    assert (out / "episodes.jsonl").read_text() == json.dumps(old) + "\n"


def test_cli_refuses_a_missing_pro_suite_with_exit_2(tmp_path):
    r = subprocess.run([sys.executable, str(ROOT / "scripts/eval_libero.py"), "--policy", "zero", "--suite",
                        "libero_10_swap", "libero_90_lan", "--out", str(tmp_path / "o"), "--no-progress"],
                       capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 2
    assert "libero_90_lan" in r.stderr and "its LIBERO-PRO suites" in r.stderr and "libero_10_swap" in r.stderr


@pytest.mark.parametrize("suite", ["libero_10_env", "libero_goal_temp", "libero_10_with_alphabet_soup"])
def test_a_registered_suite_without_its_files_is_not_installed_rather_than_unknown(suite):
    with pytest.raises(ValueError, match=rf"suite '{suite}' is registered by the installed LIBERO package but not "
                                         r"installed: its BDDL files are missing \(e.g. .*\.bddl\)"):
        EvalJobConfig(suite=suite)


def test_a_registered_variant_with_its_files_is_accepted_with_its_base_step_limit():
    cfg = EvalJobConfig(suite="libero_10_with_mug", tasks=[0], trials_per_task=1)
    assert split_suite("libero_10_with_mug") == ("libero_10", "with_mug") and max_steps_for("libero_10_with_mug") == 520
    tasks = select_tasks(cfg.suites[0], cfg.tasks)
    assert len(tasks) == 1 and Path(tasks[0].bddl_file).is_file() and tasks[0].num_init_states >= 1


def test_a_registered_suite_that_is_no_variant_says_why_it_is_refused():
    with pytest.raises(ValueError, match=r"'libero_study_table' is registered .* not a variant of a suite with "
                                         r"OpenVLA-OFT's step limit"):
        EvalJobConfig(suite="libero_study_table")
