"""The study end to end at toy size: every job trains and measures, the report is written, reruns resume."""

from __future__ import annotations

import dataclasses
import json

from vla_lie_head.study.config import load_study_config
from vla_lie_head.study.runner import make_jobs, run_study


def test_tiny_study_runs_reports_and_resumes(tmp_path):
    cfg = load_study_config("configs/study.yaml", updates={
        "tasks": ["keypose"], "heads": ["l1", "rot6d"], "parallel_jobs": 1,
        "output_dir": str(tmp_path / "results"), "runs_dir": str(tmp_path / "runs"), "docs_path": str(tmp_path / "r.md"),
        "quick": {"train_overrides": {"steps": 4, "eval_every": 2, "val_scenes": 4, "val_samples": 2, "pool_scenes": 64},
                  "eval_overrides": {"test_scenes": 4, "test_truth": 4, "num_samples": 4, "cost_repeats": 1,
                                     "closed_loop_episodes": 4}}})
    messages: list[str] = []
    out = run_study(cfg, quick=True, progress=messages.append)
    jobs, _ = make_jobs(cfg, quick=True)
    assert len(jobs) == 4 and all(j.done() for j in jobs)
    study = json.loads((out / "study.json").read_text())
    table = study["tasks"]["keypose"]["table"]
    assert set(table) == {"l1", "rot6d"} and "energy_distance" in table["rot6d"]
    assert "stoch_energy_distance" in table["rot6d"] and "orthogonality_before_max" in table["rot6d"]
    rows = [line for line in (out / "summary.md").read_text().splitlines() if line.startswith("| rot6d |")]
    assert len(rows) == 2  # the headline and the secondary table
    assert not (tmp_path / "r.md").exists()  # quick never writes the docs
    # a rerun finds every run done and starts none
    messages.clear()
    run_study(cfg, quick=True, progress=messages.append)
    assert any("4 of 4 runs already done, 0 to run" in m for m in messages)
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    assert "Wall time of the invocation that wrote this report" in before["summary.md"].decode()
    # a report-only rewrite ran nothing: it keeps the wall time and machine of the run that wrote the report, so
    # with nothing changed every file it writes is byte-identical (issue 22)
    run_study(dataclasses.replace(cfg, report_only=True), quick=True, progress=messages.append)
    after = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    assert after == before


def test_delta_report_has_the_exact_denoiser_row(tmp_path):
    """delta's reference rows: the truth and the heads' sampler with the exact denoiser (both tables)."""
    cfg = load_study_config("configs/study.yaml", updates={
        "tasks": ["delta"], "heads": ["l1", "euclidean"], "parallel_jobs": 1,
        "output_dir": str(tmp_path / "results"), "runs_dir": str(tmp_path / "runs"), "docs_path": str(tmp_path / "r.md"),
        "quick": {"train_overrides": {"steps": 2, "eval_every": 2, "val_scenes": 4, "val_samples": 2, "pool_scenes": 64},
                  "eval_overrides": {"test_scenes": 4, "test_truth": 4, "num_samples": 4, "cost_repeats": 1,
                                     "closed_loop_episodes": 4}}})
    out = run_study(cfg, quick=True, progress=lambda m: None)
    study = json.loads((out / "study.json").read_text())
    exact = study["tasks"]["delta"]["truth"]["exact_sampler"]
    # 4 samples can miss a mode of weight 0.2, so coverage is not asserted here (test_study_exact_sampler.py does)
    assert exact["precision"] < task_tolerance() and "energy_distance" in exact["stochastic"]
    assert (out / "summary.md").read_text().count("| *exact denoiser (euclidean, closed form)* |") == 2
    floors = study["tasks"]["delta"]["truth"]["floors"]
    assert set(floors) == {"l1", "euclidean"} and "energy_distance" in floors["euclidean"]["stochastic"]
    assert (out / "summary.md").read_text().count("| *floor: euclidean* |") == 2


def task_tolerance() -> float:
    from vla_lie_head.study.task_delta import DeltaTaskConfig
    return DeltaTaskConfig().hit_tolerance
