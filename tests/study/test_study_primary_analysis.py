"""The report's primary table follows the pre-registered plan: its rows, its selection rule, Holm over all."""

from __future__ import annotations

import numpy as np

from vla_lie_head.study.analysis import primary_analysis
from vla_lie_head.study.config import load_study_config
from vla_lie_head.study.report_text import _primary_section
from vla_lie_head.study.stats import holm, welch_p
from vla_lie_head.utils.config import to_dict

HEADS = ["euclidean", "lie", "so3xr3", "rotmat9", "rot6d"]


def _fake(task_offsets: dict[str, float]):
    """Runs whose test energy is ``offset + 0.01 * rank + noise`` and whose validation energy ranks them the
    *other* way round among each family, so a selection by test numbers would differ from the plan's."""
    rng = np.random.default_rng(0)
    runs, per_seed = {}, {}
    for task, off in task_offsets.items():
        runs[task], per_seed[task] = {}, {"energy_distance": {}}
        for rank, head in enumerate(HEADS):
            vals = [off + 0.01 * rank + 0.002 * rng.normal() for _ in range(5)]
            runs[task][head] = [{"seed": s, "curve": [{"val_energy": 1.0 - 0.1 * rank}]} for s in range(5)]
            per_seed[task]["energy_distance"][head] = vals
    return runs, per_seed


def test_the_primary_table_is_the_plans_tests_with_holm_over_all_of_them():
    cfg = load_study_config("configs/study.yaml")
    plan = to_dict(cfg.analysis)
    runs, per_seed = _fake({"delta": 0.2, "keypose": 0.3, "chunk": 0.4})
    out = primary_analysis(plan, cfg.tasks, runs, per_seed, cfg.alpha)
    rows = out["rows"]
    # one row per task x comparison, in the plan's order, on the plan's metric
    assert [(r["task"], r["comparison"]) for r in rows] == [
        (t, f"{a} vs {b}") for t in cfg.tasks for a, b in plan["comparisons"]]
    assert out["metric"] == plan["primary_metric"] == "energy_distance" and out["num_tests"] == len(rows) == 9
    # the families' best by final validation energy (rot6d / so3xr3 here), not by the test numbers
    fam = [r for r in rows if r["comparison"] == "best_group vs best_flat"]
    assert all(r["a"] == "so3xr3" and r["b"] == "rot6d" for r in fam)
    # Welch on the seed values, Holm across all 9 together (not within a task)
    raw = [welch_p(per_seed[r["task"]]["energy_distance"][r["a"]], per_seed[r["task"]]["energy_distance"][r["b"]])
           for r in rows]
    assert np.allclose([r["welch_p"] for r in rows], raw)
    assert np.allclose([r["holm_p"] for r in rows], holm(raw))
    # the rendered table has exactly these rows
    table = [line for line in _primary_section(out) if line.startswith("| ") and " vs " in line]
    assert len(table) == 9 and all(f"| {r['holm_p']:.3g} |" in line for r, line in zip(rows, table))


def test_a_comparison_with_a_missing_head_is_reported_not_dropped():
    cfg = load_study_config("configs/study.yaml")
    runs, per_seed = _fake({"keypose": 0.3})
    del runs["keypose"]["euclidean"], per_seed["keypose"]["energy_distance"]["euclidean"]
    out = primary_analysis(to_dict(cfg.analysis), ["keypose"], runs, per_seed, cfg.alpha)
    missing = [r for r in out["rows"] if r["comparison"] == "lie vs euclidean"]
    assert len(missing) == 1 and missing[0]["verdict"].startswith("not tested") and out["num_tests"] == 2
