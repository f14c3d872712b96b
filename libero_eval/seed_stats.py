"""Head comparisons over training seeds: the hierarchical bootstrap and a power statement.

Two questions, two tests (the report prints both):

* McNemar (``report.compare``): *do these particular trained policies differ on these episodes?*
  It pairs episodes and knows nothing of how a re-trained policy would do.
* Hierarchical bootstrap (here): *is head A better than head B*, i.e. over the distribution of
  training seeds? Seeds are resampled first, so the interval carries the seed-to-seed variance;
  with three seeds per head it is wide, and ``power`` says how wide a difference it can resolve.
"""

from __future__ import annotations

from collections import defaultdict
from typing import Any

import numpy as np

from .results import is_crash
from .stats import hierarchical_bootstrap_diff, minimum_detectable_difference, seed_variance

ASSUMED_SIGMAS = (0.0, 0.02, 0.05)  # seed-to-seed SDs of the success rate shown beside the measured one


def seed_tables(records: list[dict[str, Any]], tasks: list[tuple] | None = None) -> tuple[list[str], list[tuple], np.ndarray, np.ndarray]:
    """(trained models, tasks, k, n): successes/episodes per (trained model, task); eval seeds pooled.

    A trained model is a ``policy_id`` (its ``training_seed`` is a label of it) -- unless one training seed's
    policies each cover other tasks (one policy per task, issue 23's closed loop): then the unit is the training
    seed, its cells the per-task policies. Crashes are left out.
    """
    unit = _seed_unit(records)
    cells: dict[tuple[str, tuple], list[bool]] = defaultdict(list)
    for r in records:
        if not is_crash(r):
            cells[(unit(r), (r["suite"], r["task_id"]))].append(bool(r["success"]))
    models = sorted({m for m, _ in cells})
    tasks = tasks if tasks is not None else sorted({t for _, t in cells})
    k = np.zeros((len(models), len(tasks)))
    n = np.zeros((len(models), len(tasks)))
    for i, m in enumerate(models):
        for j, t in enumerate(tasks):
            v = cells.get((m, t), [])
            k[i, j], n[i, j] = sum(v), len(v)
    return models, tasks, k, n


def _seed_unit(records: list[dict[str, Any]]):
    """The key of a record's trained model: its training seed when that names one policy per task, else its
    ``policy_id``."""
    owners: dict[tuple, set] = defaultdict(set)
    for r in records:
        owners[(r.get("training_seed"), r["suite"], r["task_id"])].add(str(r["policy_id"]))
    per_task = all(seed is not None for seed, _, _ in owners) and all(len(v) == 1 for v in owners.values())
    several = len({r["policy_id"] for r in records}) > len({r.get("training_seed") for r in records})
    if per_task and several:
        return lambda r: f"training seed {r['training_seed']}"
    return lambda r: str(r["policy_id"])


def _complete_tasks(a: list[dict[str, Any]], b: list[dict[str, Any]]) -> list[tuple]:
    """Tasks that every trained model of both heads has episodes of (the bootstrap needs full tables)."""
    out = None
    for recs in (a, b):
        models, tasks, _, n = seed_tables(recs)
        full = {t for j, t in enumerate(tasks) if (n[:, j] > 0).all()}
        out = full if out is None else out & full
    return sorted(out or [])


def seed_level_comparison(a_name: str, a: list[dict[str, Any]], b_name: str, b: list[dict[str, Any]], *,
                          n_boot: int = 2000, confidence: float = 0.95, seed: int = 0) -> dict[str, Any]:
    """Hierarchical-bootstrap difference A - B over training seeds, and the power with this many seeds."""
    tasks = _complete_tasks(a, b)
    out: dict[str, Any] = {"a": a_name, "b": b_name, "question": "is head A better than head B over training seeds?"}
    if not tasks:
        out.update(statement=f"{a_name} vs {b_name}: no task that every trained model of both heads ran")
        return out
    ma, _, ka, na = seed_tables(a, tasks)
    mb, _, kb, nb = seed_tables(b, tasks)
    est, lo, hi, reps = hierarchical_bootstrap_diff(ka, na, kb, nb, n_boot, confidence, seed)
    excludes_zero = bool(lo > 0 or hi < 0)
    c = int(round(100 * confidence))
    # two-sided bootstrap p-value (twice the smaller tail at 0), for a multiple-testing correction across comparisons
    p_boot = float(min(1.0, 2.0 * min(np.mean(reps <= 0.0), np.mean(reps >= 0.0))))
    out.update(seeds_a=len(ma), seeds_b=len(mb), tasks=len(tasks), diff=est, ci=[lo, hi], excludes_zero=excludes_zero,
               p_bootstrap=p_boot)
    few = min(len(ma), len(mb)) < 2
    text = (f"{a_name} vs {b_name} over training seeds ({len(ma)} vs {len(mb)} seeds, {len(tasks)} tasks): "
            f"difference {100 * est:+.2f} points, {c}% hierarchical-bootstrap CI [{100 * lo:+.2f}, {100 * hi:+.2f}]"
            + (": excludes 0" if excludes_zero else ": includes 0 (no evidence that one head is better)"))
    if few:
        text += "; with a single seed per head the seed-to-seed variance is not estimated, so this is NOT a head-level CI"
    out["statement"] = text
    out["power"] = power_statement([ka / na, kb / nb], [na.sum(1), nb.sum(1)], seeds=max(3, min(len(ma), len(mb))))
    return out


def power_statement(rates: list[np.ndarray], episodes: list[np.ndarray], seeds: int = 3, alpha: float = 0.05,
                    power: float = 0.8) -> dict[str, Any]:
    """Minimum detectable difference with ``seeds`` seeds per head, for the measured seed SD and assumed ones."""
    per_seed = [r.mean(axis=1) for r in rates]  # (seeds,) rate of each trained model
    rate = float(np.mean(np.concatenate(per_seed)))
    eps = int(np.median(np.concatenate(episodes)))
    variances = [seed_variance(r, e) for r, e in zip(per_seed, episodes) if len(r) >= 2]
    measured = float(np.sqrt(np.mean(variances))) if variances else None
    sigmas = ([measured] if measured is not None else []) + [s for s in ASSUMED_SIGMAS if s != measured]
    table = [{"sigma_seed": s, "measured": (s == measured and i == 0 and measured is not None),
              "mdd": minimum_detectable_difference(s, rate, eps, seeds, alpha, power)} for i, s in enumerate(sigmas)]
    head = (f"with {seeds} seeds per head, {eps} episodes per seed and a success rate near {100 * rate:.0f}%, "
            f"a difference is detected with {int(100 * power)}% power (two-sided, alpha {alpha:g}) only if it is at least ")
    parts = [f"{100 * row['mdd']:.1f} points for a seed SD of {100 * row['sigma_seed']:.1f}"
             + (" (measured)" if row["measured"] else "") for row in table]
    return {"seeds": seeds, "episodes_per_seed": eps, "rate": rate, "alpha": alpha, "power": power,
            "sigma_seed_measured": measured, "table": table, "statement": head + "; ".join(parts) + " points"}
