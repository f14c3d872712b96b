"""The budget check: a few seeds per head at a longer training budget against the seed spread at the study's budget.

Why: the validation curve alone cannot say whether a budget is enough (it is noisy, and a curve can flatten
before a metric such as precision stops moving). The check asks the question the verdicts depend on: does
training longer move a metric by more than the spread over training seeds? For each task, head and metric
it compares the longer runs' mean with the base runs' mean, in units of the base runs' seed std; a change of
more than 2 seed stds (outside the range that about 95% of single seeds fall in) counts as "moved", i.e. the
base budget was not enough for that head and metric.

``python -m vla_lie_head.study.budget results/study_1000steps results/study --out results/budget_check.md``
reads the per-run JSON of two study output directories (``<dir>/runs/<task>/<head>-seed<k>.json``).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from .report import plateau_change
from .stats import HIGHER_IS_BETTER

METRICS = {"energy_distance": "energy dist.", "precision": "precision D", "coverage": "coverage",
           "mode_weight_error": "mode-weight err.", "success_rate": "closed-loop success"}
MOVED_IN_STDS = 2.0


def load_runs(out_dir: str | Path) -> dict[tuple[str, str], list[dict]]:
    """``(task, head) -> [run JSON, ...]`` of one study output directory (its finished runs)."""
    runs: dict[tuple[str, str], list[dict]] = {}
    for path in sorted(Path(out_dir, "runs").glob("*/*.json")):
        r = json.loads(path.read_text())
        r["metrics"]["plateau_change"] = plateau_change(r["curve"])
        runs.setdefault((r["task"], r["head"]), []).append(r)
    return runs


def _steps(runs: dict) -> int | None:
    for rs in runs.values():
        return int(rs[0]["curve"][-1]["step"])
    return None


def budget_rows(base: dict, longer: dict, metrics=tuple(METRICS)) -> list[dict]:
    """One row per (task, head, metric) that both have: base mean/std/n, longer mean/n, change in base stds."""
    rows = []
    for key in [k for k in base if k in longer]:
        for m in metrics:
            b = [r["metrics"][m] for r in base[key] if m in r["metrics"]]
            g = [r["metrics"][m] for r in longer[key] if m in r["metrics"]]
            if len(b) < 2 or not g:
                continue
            std = float(np.std(b, ddof=1))
            change = float(np.mean(g) - np.mean(b))
            z = change / std if std > 0 else (0.0 if change == 0 else math.copysign(math.inf, change))
            seeds = {r["seed"] for r in longer[key]}
            same = [r["metrics"][m] for r in base[key] if m in r["metrics"] and r["seed"] in seeds] or b
            rows.append({"task": key[0], "head": key[1], "metric": m, "base_mean": float(np.mean(b)),
                         "base_same_seeds_mean": float(np.mean(same)),
                         "base_std": std, "base_n": len(b), "long_mean": float(np.mean(g)), "long_n": len(g),
                         "long_seeds": sorted(r["seed"] for r in longer[key]), "change_in_stds": z,
                         "moved": bool(abs(z) > MOVED_IN_STDS),
                         "long_plateau_change": float(np.mean([r["metrics"]["plateau_change"] for r in longer[key]]))})
    return rows


def _ranked(sel: list[dict], key: str, sign: float) -> list[list[str]]:
    """Heads best-first as groups of equal means (e.g. several heads at closed-loop success 1.0)."""
    groups: list[list[str]] = []
    last = None
    for r in sorted(sel, key=lambda r: sign * r[key]):
        if last is not None and abs(r[key] - last) <= 1e-9:
            groups[-1].append(r["head"])
        else:
            groups.append([r["head"]])
        last = r[key]
    return groups


def ranking_rows(rows: list[dict]) -> list[dict]:
    """Per task and metric, the heads best-first at each budget (by mean over seeds), and the base order on
    the longer runs' seeds only (the same training seeds at both budgets: the order's change with budget
    without the change of seeds). ``same_best``: a head is among the best at both budgets."""
    out = []
    for task, metric in dict.fromkeys((r["task"], r["metric"]) for r in rows):
        sel = [r for r in rows if r["task"] == task and r["metric"] == metric]
        sign = -1.0 if metric in HIGHER_IS_BETTER else 1.0
        base, longer = _ranked(sel, "base_mean", sign), _ranked(sel, "long_mean", sign)
        out.append({"task": task, "metric": metric, "base": base, "longer": longer,
                    "base_same_seeds": _ranked(sel, "base_same_seeds_mean", sign),
                    "same_best": bool(set(base[0]) & set(longer[0]))})
    return out


def _order(groups: list[list[str]]) -> str:
    return " > ".join(" = ".join(g) for g in groups)


def render_rankings(rankings: list[dict]) -> list[str]:
    lines = ["## Rankings at both budgets", "", "Heads best-first by mean over seeds; *base, same seeds*: the base "
             "budget's order over only the seeds that the longer runs have; `=` joins equal means; *same best*: a head is "
             "among the best at both budgets.", "",
             "| task | metric | base (all seeds) | base, same seeds | longer | same best |", "|---|---|---|---|---|---|"]
    for r in rankings:
        lines.append(f"| {r['task']} | {METRICS.get(r['metric'], r['metric'])} | {_order(r['base'])} | "
                     f"{_order(r['base_same_seeds'])} | {_order(r['longer'])} | "
                     f"{'yes' if r['same_best'] else '**no**'} |")
    return lines + [""]


def render(rows: list[dict], base_steps: int | None, long_steps: int | None) -> str:
    lines = [f"# Budget check: {long_steps} steps against the seed spread at {base_steps} steps", "",
             "Generated by `python -m vla_lie_head.study.budget` (`vla_lie_head/study/budget.py`); do not edit by hand.",
             f"Base: every head's seeds at {base_steps} steps (mean ± seed std, n seeds). Longer: the runs that exist at "
             f"{long_steps} steps (their seeds listed). *change*: (longer mean - base mean) / base seed std; "
             f"**moved** when |change| > {MOVED_IN_STDS:g}, i.e. the base budget was not enough for that head and metric. "
             "*val. change*: the longer runs' relative change of the validation energy distance over their last quarter.", ""]
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    for task in tasks:
        lines += [f"## `{task}`", "", "| head | metric | base | longer (seeds) | change (seed stds) | moved | val. change |",
                  "|---|---|---|---|---|---|---|"]
        for r in [r for r in rows if r["task"] == task]:
            lines.append(f"| {r['head']} | {METRICS.get(r['metric'], r['metric'])} | {r['base_mean']:.3g} ± "
                         f"{r['base_std']:.2g} (n={r['base_n']}) | {r['long_mean']:.3g} ({', '.join(map(str, r['long_seeds']))}) "
                         f"| {r['change_in_stds']:+.1f} | {'**moved**' if r['moved'] else 'no'} | "
                         f"{r['long_plateau_change']:+.0%} |")
        moved = sum(r["moved"] for r in rows if r["task"] == task)
        total = sum(1 for r in rows if r["task"] == task)
        lines += ["", f"{moved} of {total} head-metric pairs moved by more than {MOVED_IN_STDS:g} seed stds.", ""]
    if not rows:
        lines.append("(no (task, head) pair has runs at both budgets)")
    else:
        lines += render_rankings(ranking_rows(rows))
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("base", help="study output dir at the study's budget (e.g. results/study_1000steps)")
    p.add_argument("longer", help="study output dir at the longer budget (e.g. results/study)")
    p.add_argument("--out", default=None, help="write the Markdown here (default: print it)")
    args = p.parse_args(argv)
    base, longer = load_runs(args.base), load_runs(args.longer)
    text = render(budget_rows(base, longer), _steps(base), _steps(longer))
    if args.out:
        Path(args.out).write_text(text)
        print(f"wrote {args.out}")
    else:
        print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
