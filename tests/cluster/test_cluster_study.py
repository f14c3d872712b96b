"""The geometry study with every run one Slurm array task: the same report numbers as the local pool."""

from __future__ import annotations

import json

from vla_lie_head.cluster.config import ClusterConfig
from vla_lie_head.cluster.jobs import slurm_executor
from vla_lie_head.study.config import load_study_config
from vla_lie_head.study.runner import make_jobs, run_study

TIMING = ("cost_ms_per_chunk",)  # measured, not computed: differs from run to run


def _cfg(root):
    return load_study_config("configs/study.yaml", updates={
        "tasks": ["keypose"], "heads": ["l1", "rot6d"], "parallel_jobs": 1,
        "output_dir": str(root / "results"), "runs_dir": str(root / "runs"), "docs_path": None,
        "quick": {"train_overrides": {"steps": 4, "eval_every": 2, "val_scenes": 4, "val_samples": 2, "pool_scenes": 64},
                  "eval_overrides": {"test_scenes": 4, "test_truth": 4, "num_samples": 4, "cost_repeats": 1,
                                     "closed_loop_episodes": 4}}})


def _numbers(out) -> dict:
    table = json.loads((out / "study.json").read_text())["tasks"]["keypose"]
    def drop(d: dict) -> dict:
        return {k: v for k, v in d.items() if k not in TIMING}

    return {h: drop(row) for h, row in table["table"].items()} | {
        "per_seed": drop(table["per_seed"]), "verdicts": drop(table["verdicts"])}


def test_a_quick_study_through_slurm_reports_the_numbers_of_a_local_one(slurm, tmp_path):
    local = run_study(_cfg(tmp_path / "local"), quick=True, progress=lambda m: None)
    cfg = _cfg(tmp_path / "slurm")
    said: list[str] = []
    cc = ClusterConfig(engine="slurm", poll_s=1.0, time_min=20)
    out = run_study(cfg, quick=True, progress=said.append,
                    executor=slurm_executor(cc, tmp_path / "slurm" / "logs", "vla-study", say=said.append))
    # configs/study.yaml trains the seeds of one task x head together: one array task per (task, head)
    tasks = 2 if cfg.train.ensemble_seeds else 4
    assert any("submitted array" in m and f"({tasks} tasks)" in m for m in said), said
    assert sum(": ok" in m for m in said) == 4
    assert all(j.done() for j in make_jobs(cfg, quick=True)[0])
    assert _numbers(out) == _numbers(local)
    # a rerun submits nothing: every run is done
    said.clear()
    run_study(cfg, quick=True, progress=said.append, executor=slurm_executor(cc, tmp_path / "logs", "x"))
    assert any("4 of 4 runs already done, 0 to run" in m for m in said) and not any("submitted" in m for m in said)
