"""The pre-registered primary analysis (``study.analysis``): a fixed list of tests, Holm across all of them.

Why a plan: issue 9's report picked the best head by its mean after the fact and corrected only within each
metric, over ~30 verdicts. Here the primary tests are named before the runs: per task, the plan's pairs on
one metric (energy distance), each a Welch t-test on the training-seed values, and Holm's step-down
correction over every primary test of every task together. A family's best (``best_group``, ``best_flat``)
is chosen by the mean final *validation* energy distance (the validation set, not the test set it is then
scored on) -- a selection stated in advance, although it shares the training seeds with the test.
"""

from __future__ import annotations

import numpy as np

from .stats import holm, mean_std, permutation_p, welch_p


def final_validation(runs: list[dict]) -> float:
    """Mean over a head's runs of the last validation energy distance of training."""
    return float(np.mean([r["curve"][-1]["val_energy"] for r in runs if r.get("curve")]))


def resolve(name: str, plan: dict, runs_by_head: dict[str, list[dict]]) -> str | None:
    """A plan entry -> a head: itself, or a family's best by final validation energy (None: no run)."""
    family = {"best_group": plan["group_geometries"], "best_flat": plan["flat_geometries"]}.get(name)
    if family is None:
        return name if runs_by_head.get(name) else None
    present = [h for h in family if runs_by_head.get(h)]
    return min(present, key=lambda h: final_validation(runs_by_head[h])) if present else None


def primary_analysis(plan: dict, tasks: list[str], runs: dict, per_seed: dict, alpha: float) -> dict:
    """The primary table: one row per (task, comparison) of the plan, Holm over all rows.

    ``runs[task][head]``: the runs; ``per_seed[task][metric][head]``: per-seed metric values.
    """
    metric = plan["primary_metric"]
    rows = []
    for task in plan.get("tasks") or tasks:
        by_head = runs.get(task, {})
        for a_name, b_name in plan["comparisons"]:
            a, b = resolve(a_name, plan, by_head), resolve(b_name, plan, by_head)
            va = per_seed.get(task, {}).get(metric, {}).get(a, []) if a else []
            vb = per_seed.get(task, {}).get(metric, {}).get(b, []) if b else []
            row = {"task": task, "comparison": f"{a_name} vs {b_name}", "a": a, "b": b, "n_a": len(va), "n_b": len(vb)}
            if len(va) >= 2 and len(vb) >= 2:
                row.update(mean_a=mean_std(va), mean_b=mean_std(vb), difference=float(np.mean(va) - np.mean(vb)),
                           welch_p=welch_p(va, vb), permutation_p=permutation_p(va, vb))
            rows.append(row)
    tested = [r for r in rows if "welch_p" in r]
    for r, q in zip(tested, holm([r["welch_p"] for r in tested]) if tested else []):
        r["holm_p"] = q
        lower = r["a"] if r["difference"] < 0 else r["b"]
        r["verdict"] = (f"{lower} lower (better), beyond the seed spread" if q < alpha
                        else "no difference beyond the seed spread")
    for r in rows:
        r.setdefault("verdict", "not tested (fewer than 2 seeds on a side)")
    return {"metric": metric, "alpha": alpha, "num_tests": len(tested), "correction": "holm over all primary tests",
            "rows": rows}


__all__ = ["final_validation", "primary_analysis", "resolve"]
