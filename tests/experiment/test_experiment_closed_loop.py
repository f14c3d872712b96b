"""The closed loop's document: the harness's report over per-task policies, the pre-registered comparisons
with Holm, the measured cost. Episode records are written as the harness writes them (fields it reads)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from libero_eval.report import write_report
from vla_lie_head.experiment import load_experiment_config, make_plan
from vla_lie_head.experiment.closed_loop import (SECONDS_FILE, condition_text, primary_lines, training_lines,
                                                write_closed_loop_doc)

ROOT = Path(__file__).resolve().parents[2]


def records(name: str, head: str, seed: int, task: int, successes: int, trials: int = 10) -> list[dict]:
    return [{"policy_id": name, "group": head, "training_seed": seed, "eval_seed": 0, "suite": "libero_10",
             "task_id": task, "task_name": f"task{task}", "trial": t, "success": t < successes, "steps": 200,
             "seconds": 12.5, "error": None, "actions_sha": f"{name}{t}"} for t in range(trials)]


def test_the_document_holds_the_primary_table_the_report_and_the_cost(tmp_path):
    pytest.importorskip("libero.libero")  # the plan names the tasks' files from LIBERO's registry
    cfg = load_experiment_config(ROOT / "configs/experiment_libero_closed_loop.yaml", [
        f"runs_dir={tmp_path}/runs", f"output_dir={tmp_path}/out", f"docs_path={tmp_path}/docs/results_libero.md",
        "closed_loop.tasks=[0,1]", "closed_loop.trials_per_task=10"])
    plan = make_plan(cfg)
    rate = {"l1": 6, "euclidean": 8, "lie": 8}
    for ev in plan.eval_jobs:
        task, head, seed = ev.name.split("-")
        ev.out_dir.mkdir(parents=True)
        recs = records(ev.name, head, int(seed[4:]), int(task[1:]), rate[head] - int(seed[4:]) % 2)
        if ev.name != "t1-lie-seed2":   # one cell recorded before the records carried the goal predicates
            for r in recs:
                r["goals"] = {"in a basket": True, "in b basket": r["success"]}
        (ev.out_dir / "episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    (plan.output_dir / SECONDS_FILE).write_text(json.dumps({j.name: {"seconds": 360.0, "threads": 1}
                                                            for j in plan.train_jobs}))
    compare = [tuple(c) for c in cfg.closed_loop.comparisons]
    write_report([ev.out_dir / "episodes.jsonl" for ev in plan.eval_jobs], plan.output_dir / "report",
                 comparisons=compare, n_boot=400)
    text = write_closed_loop_doc(plan).read_text()
    assert "## Primary analysis (pre-registered)" in text and "Holm" in text
    assert "condition (a), privileged state" in text  # named from configs/libero_state.yaml's state-mlp
    assert "| lie | euclidean | 3 vs 3 | 2 | +0.0 |" in text  # identical rates: no difference
    assert "* training: 18 runs recorded, 1.80 CPU-hours" in text
    assert f"* evaluation: {18 * 10 * 12.5 / 3600:.2f} CPU-hours" in text
    assert "| t0-lie-seed1 | lie | 1 | 10 | 70.00 |" in text  # every head x seed x task is in the table
    assert "summary.png" in text
    assert "## How far the episodes got" in text
    assert "| t0-lie-seed1 | lie | 10 (10) | 0 / 3 / 7 | a 100%, b 70% |" in text
    assert "(not counted): t1-lie-seed2" in text


def test_holm_adjusts_the_bootstrap_p_values_together():
    rows = [{"a": "lie", "b": "l1", "seeds_a": 3, "seeds_b": 3, "tasks": 3, "diff": 0.2, "ci": [0.1, 0.3],
             "p_bootstrap": 0.01},
            {"a": "lie", "b": "euclidean", "seeds_a": 3, "seeds_b": 3, "tasks": 3, "diff": 0.05, "ci": [-0.1, 0.2],
             "p_bootstrap": 0.03}]
    text = "\n".join(primary_lines({"seed_level": rows}))
    assert "| 0.01 | 0.02 | differ |" in text and "| 0.03 | 0.03 | differ |" in text
    rows[1]["p_bootstrap"] = 0.3
    assert "| 0.3 | 0.3 | no evidence of a difference |" in "\n".join(primary_lines({"seed_level": rows}))
    explored = "\n".join(primary_lines({"seed_level": rows}, exploratory=True))
    assert "EXPLORATORY" in explored and "pre-registered)" not in explored


def test_the_condition_is_named_from_the_training_config():
    assert condition_text(ROOT / "configs/libero_state.yaml", "lie").startswith("condition (a), privileged state")
    assert condition_text(ROOT / "configs/libero_vision_tiny.yaml", "lie").startswith("condition (b), the ")


def test_a_block_runs_its_cells_and_the_document_stays_the_whole_grids(tmp_path):
    """``only_tasks`` / ``only_seeds`` pick one block: its cells train and evaluate; the report covers every cell
    evaluated so far (earlier blocks too) and the document says which cells have not run."""
    pytest.importorskip("libero.libero")
    base = [f"runs_dir={tmp_path}/runs", f"output_dir={tmp_path}/out", f"docs_path={tmp_path}/docs/results_libero.md",
            "closed_loop.tasks=[0,1]", "closed_loop.trials_per_task=10"]
    first = make_plan(load_experiment_config(ROOT / "configs/experiment_libero_closed_loop.yaml",
                                             [*base, "closed_loop.only_tasks=[0]", "closed_loop.only_seeds=[0]"]))
    assert [j.name for j in first.train_jobs] == ["t0-l1-seed0", "t0-euclidean-seed0", "t0-lie-seed0"]
    assert [j.name for j in first.eval_jobs] == [j.name for j in first.train_jobs] and len(first.grid) == 18
    for ev in first.eval_jobs:  # the first block evaluated
        ev.out_dir.mkdir(parents=True)
        _, head, seed = ev.name.split("-")
        (ev.out_dir / "episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records(ev.name, head, 0, 0, 7)))
    second = make_plan(load_experiment_config(ROOT / "configs/experiment_libero_closed_loop.yaml",
                                              [*base, "closed_loop.only_tasks=[0]", "closed_loop.only_seeds=[1]"]))
    reported = [Path(a).parent.name for a in second.report_command if a.endswith("episodes.jsonl")]
    assert reported == ["t0-l1-seed0", "t0-l1-seed1", "t0-euclidean-seed0", "t0-euclidean-seed1", "t0-lie-seed0",
                        "t0-lie-seed1"]  # the earlier block's cells and this block's, in grid order
    text = write_closed_loop_doc(first).read_text()
    assert "* cells evaluated: 3 of 18 (task x head x training seed)" in text
    assert "**not run yet**" in text and "t1-lie-seed2" in text and "t0-lie-seed0," not in text
    rows = {"seed_level": [{"a": "lie", "b": "l1", "seeds_a": 1, "seeds_b": 1, "tasks": 1, "diff": -0.1,
                            "ci": [-0.2, -0.02], "p_bootstrap": 0.01}]}
    assert "| interim (grid incomplete): no verdict |" in "\n".join(primary_lines(rows, complete=False))
    with pytest.raises(ValueError, match=r"closed_loop.only_tasks: expected a subset of closed_loop.tasks \[0, 1\]"):
        load_experiment_config(ROOT / "configs/experiment_libero_closed_loop.yaml", [*base, "closed_loop.only_tasks=[7]"])
    with pytest.raises(ValueError, match=r"closed_loop.only_seeds: expected a subset of seeds \[0, 1, 2\]"):
        make_plan(load_experiment_config(ROOT / "configs/experiment_libero_closed_loop.yaml",
                                         [*base, "closed_loop.only_seeds=[5]"]))


def test_the_training_table_states_each_runs_plateau_by_the_studys_rule(tmp_path):
    """The last quarter's relative change of the validation action error, the 3% rule of the geometry study."""
    pytest.importorskip("libero.libero")
    cfg = load_experiment_config(ROOT / "configs/experiment_libero_closed_loop.yaml", [
        f"runs_dir={tmp_path}/runs", f"output_dir={tmp_path}/out", f"docs_path={tmp_path}/docs/results_libero.md",
        "closed_loop.only_tasks=[0]", "closed_loop.only_seeds=[0]"])
    plan = make_plan(cfg)
    from vla_lie_head.policy_dir import POLICY_FILES

    curves = {"t0-l1-seed0": [0.8, 0.4, 0.2, 0.1, 0.099], "t0-lie-seed0": [0.8, 0.4, 0.2, 0.1, 0.08],
              "t0-euclidean-seed0": [0.8, 0.5]}  # still training: no policy directory yet
    for job in plan.train_jobs:
        if job.name in curves:
            job.run_dir.mkdir(parents=True)
            lines = [json.dumps({"step": 1000 * i, "split": "val", "val/action_l1": v})
                     for i, v in enumerate(curves[job.name])]
            (job.run_dir / "metrics.jsonl").write_text("\n".join(lines) + "\n")
            if job.name != "t0-euclidean-seed0":
                job.policy_dir.mkdir(parents=True)
                for name in POLICY_FILES:
                    (job.policy_dir / name).write_text("{}")
    plan.output_dir.mkdir(parents=True)
    (plan.output_dir / SECONDS_FILE).write_text(json.dumps({"t0-l1-seed0": {"seconds": 141.8, "threads": 1}}))
    text = "\n".join(training_lines(plan))
    assert "| t0-l1-seed0 | 4000 | 0.8000 -> 0.0990 | -1.0% | yes | 142 |" in text  # 0.1 at step 3000 -> 0.099
    assert "| t0-lie-seed0 | 4000 | 0.8000 -> 0.0800 | -20.0% | no | - |" in text
    assert "t0-euclidean-seed0" not in text  # not finished: no row
    later = make_plan(load_experiment_config(ROOT / "configs/experiment_libero_closed_loop.yaml", [
        f"runs_dir={tmp_path}/runs", f"output_dir={tmp_path}/out", "closed_loop.only_tasks=[0]",
        "closed_loop.only_seeds=[1]"]))
    assert "| t0-lie-seed0 | 4000 |" in "\n".join(training_lines(later))  # a later block's document keeps them
    import shutil

    shutil.rmtree(tmp_path / "runs")  # scratch deleted between sessions: the results' ledger still has the curves
    assert "| t0-lie-seed0 | 4000 | 0.8000 -> 0.0800 | -20.0% | no | - |" in "\n".join(training_lines(later))
    assert "t0-euclidean-seed0" not in "\n".join(training_lines(later))  # never finished: never kept


def test_transcribed_rows_of_deleted_runs_stay_in_the_table_and_name_their_figure(tmp_path):
    """Cells whose run directories went before the ledger existed: the summary the document had printed, kept."""
    pytest.importorskip("libero.libero")
    from vla_lie_head.experiment.closed_loop import plot_learning_curves
    from vla_lie_head.experiment.training_curves import CURVES_FILE, write_entry

    cfg = load_experiment_config(ROOT / "configs/experiment_libero_closed_loop.yaml", [
        f"runs_dir={tmp_path}/runs", f"output_dir={tmp_path}/out", f"docs_path={tmp_path}/docs/results_libero.md",
        "closed_loop.only_tasks=[1]", "closed_loop.only_seeds=[0]"])
    plan = make_plan(cfg)
    write_entry(plan.output_dir / CURVES_FILE, "t0-l1-seed0", {
        "summary": {"first": 0.3876, "last": 0.0321, "steps": 16000, "change": -0.125},
        "source": "transcribed", "figure": "learning_curves_t0.png"})
    assert "| t0-l1-seed0 | 16000 | 0.3876 -> 0.0321 | -12.5% | no | - |" in "\n".join(training_lines(plan))
    assert plot_learning_curves(plan, tmp_path / "curves.png") is None  # no full curve to draw yet
    text = write_closed_loop_doc(plan).read_text()
    assert "Learning curves of t0-l1-seed0" in text and "learning_curves_t0.png" in text


def test_the_second_grid_differs_from_the_first_only_in_its_declared_budget():
    """v2 (configs/experiment_libero_closed_loop_v2.yaml) is v1 with 4x the training steps for every head alike:
    same demos, tasks, heads, seeds, trials and comparisons; its own name, outputs and document."""
    assert_differs_only_in_budget("experiment_libero_closed_loop.yaml", "experiment_libero_closed_loop_v2.yaml",
                                  ["optim.max_steps=16000", "optim.num_steps_before_decay=12000"])


def test_the_third_grid_differs_from_the_second_only_in_its_declared_demos():
    """v3 (configs/experiment_libero_closed_loop_v3.yaml) is v2 trained on 200 demos per task instead of 50:
    the same tasks, heads, seeds, budget, trials and comparisons; its own data, name, outputs and document."""
    from vla_lie_head.utils.config import to_dict

    v2 = to_dict(load_experiment_config(ROOT / "configs/experiment_libero_closed_loop_v2.yaml"))
    v3 = to_dict(load_experiment_config(ROOT / "configs/experiment_libero_closed_loop_v3.yaml"))
    assert (v2["closed_loop"].pop("data_dir"), v3["closed_loop"].pop("data_dir")) == (
        "data/libero_scripted/regenerated", "data/libero_scripted_200/regenerated")
    for key in ("name", "docs_path"):
        assert v2.pop(key) != v3.pop(key)
    assert v2 == v3


def test_the_fourth_grid_differs_from_the_third_only_in_its_declared_dart_demos_and_labels():
    """v4 (configs/experiment_libero_closed_loop_v4.yaml) is v3 with demos recorded under DART execution noise and
    the policies trained on the expert's clean actions: its own data, one more training override (the labels'
    key), its own name, outputs and document; the tasks, heads, seeds, budget, trials and comparisons are v3's."""
    from vla_lie_head.utils.config import to_dict

    v3 = to_dict(load_experiment_config(ROOT / "configs/experiment_libero_closed_loop_v3.yaml"))
    v4 = to_dict(load_experiment_config(ROOT / "configs/experiment_libero_closed_loop_v4.yaml"))
    assert (v3["closed_loop"].pop("data_dir"), v4["closed_loop"].pop("data_dir")) == (
        "data/libero_scripted_200/regenerated", "data/libero_scripted_dart/regenerated")
    assert v4["closed_loop"].pop("train_overrides") == [*v3["closed_loop"].pop("train_overrides"),
                                                         "data.action_key=expert_actions"]
    for key in ("name", "docs_path"):
        assert v3.pop(key) != v4.pop(key)
    assert v3 == v4


def assert_differs_only_in_budget(first: str, second: str, overrides: list[str]) -> None:
    """``configs/<second>`` is ``configs/<first>`` with ``overrides`` as its training overrides, its own name and
    document, and nothing else changed."""
    from vla_lie_head.utils.config import to_dict

    a = to_dict(load_experiment_config(ROOT / "configs" / first))
    b = to_dict(load_experiment_config(ROOT / "configs" / second))
    assert b["closed_loop"].pop("train_overrides") == overrides
    assert a["closed_loop"].pop("train_overrides") == []
    for key in ("name", "docs_path"):
        assert a.pop(key) != b.pop(key)
    assert a == b


def test_the_episode_noise_variant_reevaluates_v2s_policies_beside_its_episodes():
    """configs/experiment_libero_closed_loop_v2_noise_episode.yaml: v2 in everything but the seeding and the
    document; it trains nothing new (v2's run directories) and writes its episodes and report beside v2's."""
    pytest.importorskip("libero.libero")
    from vla_lie_head.utils.config import to_dict

    v2_cfg = load_experiment_config(ROOT / "configs/experiment_libero_closed_loop_v2.yaml")
    var_cfg = load_experiment_config(ROOT / "configs/experiment_libero_closed_loop_v2_noise_episode.yaml")
    v2, var = to_dict(v2_cfg), to_dict(var_cfg)
    assert (v2["closed_loop"].pop("noise_seeding"), var["closed_loop"].pop("noise_seeding")) == ("chunk", "episode")
    assert (v2["closed_loop"].pop("exploratory"), var["closed_loop"].pop("exploratory")) == (False, True)
    assert v2.pop("docs_path") != var.pop("docs_path") and v2 == var
    a, b = make_plan(v2_cfg), make_plan(var_cfg)
    assert [j.run_dir for j in a.train_jobs] == [j.run_dir for j in b.train_jobs]
    ev_a, ev_b = a.eval_jobs[0], b.eval_jobs[0]
    assert ev_a.out_dir.parent.name == "episodes" and ev_b.out_dir.parent.name == "episodes-noise-episode"
    assert ev_a.name == ev_b.name  # the same policy id: the records' identity (noise_seeding) tells them apart
    assert ev_b.command[-2:] == ["--set", "noise_seeding=episode"]
    assert b.report_command[b.report_command.index("--out") + 1].endswith("report-noise-episode")
    with pytest.raises(ValueError, match=r"closed_loop.noise_seeding: expected one of \('chunk', 'episode'\)"):
        load_experiment_config(ROOT / "configs/experiment_libero_closed_loop_v2.yaml", ["closed_loop.noise_seeding=x"])


def test_training_results_reach_the_ledger_as_each_run_ends_and_a_resumed_run_says_so(tmp_path):
    """``run_training(on_result=...)`` hands over each result when its run ends (not when all have), so a crash of
    a later run keeps the earlier one's seconds; a run continued from a checkpoint is marked resumed."""
    import sys

    from vla_lie_head.experiment.plan import ExperimentPlan, TrainJob
    from vla_lie_head.experiment.runner import run_training
    from vla_lie_head.policy_dir import POLICY_FILES

    def job(name: str, seconds: float) -> TrainJob:
        run = tmp_path / "runs" / name
        script = (f"import time, pathlib; time.sleep({seconds}); p = pathlib.Path({str(run / 'policy')!r}); "
                  f"p.mkdir(parents=True, exist_ok=True); [(p / n).write_text('{{}}') for n in {list(POLICY_FILES)!r}]")
        return TrainJob("l1", 0, run, [sys.executable, "-c", script], task=name)

    fast, slow = job("t0", 0.0), job("t1", 3.0)
    (slow.run_dir / "checkpoints" / "step_00000010").mkdir(parents=True)  # an interrupted run: it resumes
    cfg = load_experiment_config(ROOT / "configs/experiment_libero_closed_loop.yaml", ["parallel_jobs=2"])
    plan = ExperimentPlan(cfg, False, [slow, fast], [], tmp_path / "out")
    seen: list[tuple[str, bool]] = []
    results = run_training(plan, progress=lambda _msg: None,
                           on_result=lambda r: seen.append((r["name"], fast.done() and not slow.done())))
    assert seen[0] == ("t0-l1-seed0", True)  # the fast run was handed over while the slow one still ran
    assert [r["name"] for r in results] == ["t1-l1-seed0", "t0-l1-seed0"]  # returned in the plan's order
    assert [r["resumed"] for r in results] == [True, False] and all(r["status"] == "ok" for r in results)


def test_condition_b_is_evaluated_at_the_resolution_its_demos_were_rendered_at():
    """configs/experiment_libero_closed_loop_vision.yaml trains on the 128-px demos, so its evaluation renders
    128-px frames (``--set resolution=128``, part of each record's identity); condition (a) renders no camera and
    keeps the harness's default."""
    pytest.importorskip("libero.libero")
    vision = load_experiment_config(ROOT / "configs/experiment_libero_closed_loop_vision.yaml")
    state = load_experiment_config(ROOT / "configs/experiment_libero_closed_loop_v2.yaml")
    assert vision.closed_loop.eval_resolution == 128 and state.closed_loop.eval_resolution is None
    ev = make_plan(vision).eval_jobs[0]
    assert ev.command[-4:] == ["--set", "noise_seeding=chunk", "--set", "resolution=128"]
    assert not any(a.startswith("resolution=") for a in make_plan(state).eval_jobs[0].command)
    for bad, said in (("0", "expected a positive int"), ("true", "expected an integer or null"),
                      ("1.5", "expected an integer or null")):
        with pytest.raises(ValueError, match=f"closed_loop.eval_resolution: {said}"):
            load_experiment_config(ROOT / "configs/experiment_libero_closed_loop_vision.yaml",
                                   [f"closed_loop.eval_resolution={bad}"])


def test_condition_bs_second_budget_differs_from_the_first_only_in_its_steps():
    """configs/experiment_libero_closed_loop_vision_v2.yaml: v1 of condition (b) with 32000 steps (the issue's
    ~1 CPU-hour at v1's measured rate) and the decay at 3/4 of them; its own name and document."""
    assert_differs_only_in_budget("experiment_libero_closed_loop_vision.yaml",
                                  "experiment_libero_closed_loop_vision_v2.yaml",
                                  ["optim.max_steps=32000", "optim.num_steps_before_decay=24000"])


def test_the_fifth_grid_differs_from_the_fourth_only_in_its_aggregated_data_and_its_one_task():
    """v5 (configs/experiment_libero_closed_loop_v5.yaml) is v4 trained on DAgger's aggregated dataset (v4's DART
    demos and the takeover demos its policies drove): its own data, task 0 only (the drivers are task-0 policies),
    its own name and document; the heads, seeds, budget, labels' key, trials and comparisons are v4's."""
    from vla_lie_head.utils.config import to_dict

    v4 = to_dict(load_experiment_config(ROOT / "configs/experiment_libero_closed_loop_v4.yaml"))
    v5 = to_dict(load_experiment_config(ROOT / "configs/experiment_libero_closed_loop_v5.yaml"))
    assert (v4["closed_loop"].pop("data_dir"), v5["closed_loop"].pop("data_dir")) == (
        "data/libero_scripted_dart/regenerated", "data/libero_scripted_dagger/aggregated")
    assert (v4["closed_loop"].pop("tasks"), v5["closed_loop"].pop("tasks")) == ([0, 1, 7], [0])
    for key in ("name", "docs_path"):
        assert v4.pop(key) != v5.pop(key)
    assert v4 == v5


def test_the_sixth_grid_is_the_fifth_on_task_one():
    """v6 (configs/experiment_libero_closed_loop_v6.yaml) is v5's recipe on task 1: its own aggregated data (v4's
    task-1 DART demos and the takeover demos v4's task-1 policies drove), task 1, its own name and document; the
    heads, seeds, budget, labels' key, trials and comparisons are v5's."""
    from vla_lie_head.utils.config import to_dict

    v5 = to_dict(load_experiment_config(ROOT / "configs/experiment_libero_closed_loop_v5.yaml"))
    v6 = to_dict(load_experiment_config(ROOT / "configs/experiment_libero_closed_loop_v6.yaml"))
    assert (v5["closed_loop"].pop("data_dir"), v6["closed_loop"].pop("data_dir")) == (
        "data/libero_scripted_dagger/aggregated", "data/libero_scripted_dagger_t1/aggregated")
    assert (v5["closed_loop"].pop("tasks"), v6["closed_loop"].pop("tasks")) == ([0], [1])
    for key in ("name", "docs_path"):
        assert v5.pop(key) != v6.pop(key)
    assert v5 == v6
