"""Success rates and comparisons from episode files: JSON, a Markdown table and a bar plot.

* per policy: overall and per-task rates with Wilson intervals; an episode that crashed counts as a
  failure by default (OpenVLA-OFT's rule, ``crashes="failure"``) or is left out (``"exclude"``), and the
  crash count is shown beside every rate either way;
* per group (e.g. one head over its training seeds): mean and standard deviation over runs (a run =
  one policy x one eval seed; the paper's table), and a bootstrap CI over runs and tasks;
* pairwise: the same episodes under two policies/groups, McNemar's exact test and a paired
  bootstrap CI of the difference, with an explicit statement when it is not significant
  (question: do *these trained policies* differ?), and beside it the hierarchical bootstrap over
  training seeds with a power statement (question: does *the head* differ? ``seed_stats``);
* by suite, and the LIBERO-PRO robustness table (``robustness``).
"""

from __future__ import annotations

import itertools
import json
from collections import defaultdict
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from .identity import check_consistent
from .results import combine_records, crashed, is_crash, read_records, scored
from .robustness import by_suite, robustness_markdown, robustness_rows
from .seed_stats import seed_level_comparison
from .stats import bootstrap_mean_ci, mcnemar_exact, mean_std, paired_bootstrap_diff, wilson_interval

ALPHA = 0.05


def load_records(paths: Iterable[str | Path]) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    named = []
    for p in paths:
        if not Path(p).is_file():
            raise FileNotFoundError(f"episode file not found: {p}")
        named.append((str(p), read_records(p)))
    check_consistent((source, rec) for source, recs in named for rec in recs)
    chosen, rep = combine_records(named)
    return list(chosen.values()), {"inputs": rep.inputs, "duplicates": rep.duplicates,
                                   "superseded_crashes": rep.superseded_crashes, "conflicts": rep.conflicts}


def _rate(k: int, n: int, confidence: float) -> dict[str, Any]:
    lo, hi = wilson_interval(k, n, confidence)
    return {"n": n, "successes": k, "rate": (k / n if n else None), "wilson": [lo, hi]}


def _policy_summary(recs: list[dict[str, Any]], confidence: float) -> dict[str, Any]:
    ok = [r for r in recs if not is_crash(r)]
    k = sum(bool(r["success"]) for r in ok)
    out = _rate(k, len(ok), confidence)
    out.update(group=recs[0].get("group") or recs[0]["policy_id"], training_seed=recs[0].get("training_seed"),
               suites=sorted({r["suite"] for r in recs}), crashes=sum(crashed(r) for r in recs))
    by_seed: dict[int, list] = defaultdict(list)
    by_task: dict[tuple, list] = defaultdict(list)
    for r in ok:
        by_seed[r["eval_seed"]].append(r)
        by_task[(r["suite"], r["task_id"])].append(r)
    out["by_eval_seed"] = {str(s): _rate(sum(bool(r["success"]) for r in v), len(v), confidence)
                           for s, v in sorted(by_seed.items())}
    out["by_task"] = {f"{s}/{t}": {"name": v[0].get("task_name"), **_rate(sum(bool(r["success"]) for r in v), len(v), confidence),
                                   "crashes": sum(crashed(r) for r in v)}
                      for (s, t), v in sorted(by_task.items())}
    return out


def _runs(recs: list[dict[str, Any]]) -> dict[tuple, list[dict[str, Any]]]:
    runs: dict[tuple, list] = defaultdict(list)
    for r in recs:
        if not is_crash(r):
            runs[(r["policy_id"], r["eval_seed"])].append(r)
    return runs


def _group_summary(recs: list[dict[str, Any]], n_boot: int, confidence: float, seed: int) -> dict[str, Any]:
    runs = _runs(recs)
    tasks = sorted({(r["suite"], r["task_id"]) for r in recs if not is_crash(r)})
    names = {(r["suite"], r["task_id"]): r.get("task_name") for r in recs}
    matrix = np.full((len(runs), len(tasks)), np.nan)
    run_rows = []
    for i, ((pid, es), rr) in enumerate(sorted(runs.items(), key=lambda kv: (str(kv[0][0]), kv[0][1]))):
        k = sum(bool(r["success"]) for r in rr)
        run_rows.append({"policy_id": pid, "training_seed": rr[0].get("training_seed"), "eval_seed": es,
                         "n": len(rr), "rate": k / len(rr)})
        per: dict[tuple, list] = defaultdict(list)
        for r in rr:
            per[(r["suite"], r["task_id"])].append(bool(r["success"]))
        for j, t in enumerate(tasks):
            if per.get(t):
                matrix[i, j] = float(np.mean(per[t]))
    mean, std = mean_std([r["rate"] for r in run_rows])
    lo, hi = bootstrap_mean_ci(matrix, n_boot, confidence, seed) if run_rows else (float("nan"), float("nan"))
    by_task = {}
    for j, t in enumerate(tasks):
        col = [float(x) for x in matrix[:, j] if not np.isnan(x)]
        m, s = mean_std(col)
        by_task[f"{t[0]}/{t[1]}"] = {"name": names.get(t), "mean": m, "std": s,
                                     "crashes": sum(crashed(r) for r in recs if (r["suite"], r["task_id"]) == t)}
    return {"policies": sorted({str(r["policy_id"]) for r in recs}), "runs": run_rows, "mean": mean, "std": std,
            "bootstrap_ci": [lo, hi], "episodes": sum(len(v) for v in runs.values()),
            "crashes": sum(crashed(r) for r in recs), "by_task": by_task}


def _pair_key_sets(recs: list[dict[str, Any]]) -> tuple[dict | None, dict | None]:
    ok = [r for r in recs if not is_crash(r)]
    with_ts = {(r.get("training_seed"), r["eval_seed"], r["suite"], r["task_id"], r["trial"]): r for r in ok}
    without = {(r["eval_seed"], r["suite"], r["task_id"], r["trial"]): r for r in ok}
    return (with_ts if len(with_ts) == len(ok) else None), (without if len(without) == len(ok) else None)


def compare(a_name: str, a: list[dict[str, Any]], b_name: str, b: list[dict[str, Any]], *, n_boot: int = 2000,
            confidence: float = 0.95, seed: int = 0, alpha: float = ALPHA) -> dict[str, Any]:
    """Paired comparison of two sets of records on the episodes both have completed."""
    a1, a2 = _pair_key_sets(a)
    b1, b2 = _pair_key_sets(b)
    pairing, ka, kb = None, None, None
    if a1 is not None and b1 is not None and set(a1) & set(b1):
        pairing, ka, kb = "training_seed, eval_seed, task, trial", a1, b1
    elif a2 is not None and b2 is not None:
        pairing, ka, kb = "eval_seed, task, trial", a2, b2
    out: dict[str, Any] = {"a": a_name, "b": b_name, "pairing": pairing}
    if pairing is None:
        out.update(pairs=0, significant=False,
                   statement=f"{a_name} vs {b_name}: episodes cannot be paired (give each policy a distinct training seed)")
        return out
    keys = sorted(set(ka) & set(kb), key=str)
    xa = np.array([bool(ka[k]["success"]) for k in keys], dtype=float)
    xb = np.array([bool(kb[k]["success"]) for k in keys], dtype=float)
    both = int(((xa == 1) & (xb == 1)).sum())
    only_a = int(((xa == 1) & (xb == 0)).sum())
    only_b = int(((xa == 0) & (xb == 1)).sum())
    neither = len(keys) - both - only_a - only_b
    p = mcnemar_exact(only_a, only_b)
    diff, lo, hi = paired_bootstrap_diff(xa, xb, n_boot, confidence, seed)
    sig = bool(len(keys) > 0 and p < alpha)
    pct = lambda x: f"{100 * x:+.2f}"  # noqa: E731
    if not keys:
        text = f"{a_name} vs {b_name}: no common episodes"
    else:
        text = (f"{a_name} vs {b_name}: difference {pct(diff)} points on {len(keys)} paired episodes "
                f"({int(100 * confidence)}% CI [{pct(lo)}, {pct(hi)}]), McNemar exact p = {p:.3g}: "
                + ("significant" if sig else "NOT significant") + f" at the {alpha:g} level")
    out.update(pairs=len(keys), both=both, a_only=only_a, b_only=only_b, neither=neither,
               rate_a=(float(xa.mean()) if keys else None), rate_b=(float(xb.mean()) if keys else None),
               diff=diff, diff_ci=[lo, hi], mcnemar_p=p, significant=sig, statement=text,
               unpaired_a=len(ka) - len(keys), unpaired_b=len(kb) - len(keys))
    return out


def summarize(records: list[dict[str, Any]], comparisons: list[tuple[str, str]] | None = None, *,
              n_boot: int = 2000, confidence: float = 0.95, seed: int = 0, crashes: str = "failure") -> dict[str, Any]:
    """Everything the report shows, as plain JSON-able values; ``crashes``: see ``results.scored``."""
    n_crashes = sum(is_crash(r) for r in records)
    records = scored(records, crashes)
    by_policy: dict[str, list] = defaultdict(list)
    by_group: dict[str, list] = defaultdict(list)
    for r in records:
        by_policy[str(r["policy_id"])].append(r)
        by_group[str(r.get("group") or r["policy_id"])].append(r)
    summary: dict[str, Any] = {
        "records": len(records), "crashes": n_crashes, "crash_mode": crashes, "confidence": confidence,
        "alpha": ALPHA, "policies": {p: _policy_summary(v, confidence) for p, v in sorted(by_policy.items())},
        "groups": {g: _group_summary(v, n_boot, confidence, seed) for g, v in sorted(by_group.items())},
    }
    if comparisons is None:
        comparisons = list(itertools.combinations(sorted(by_group), 2))
    results, seed_level = [], []
    for a, b in comparisons:
        ra = by_group.get(a) or by_policy.get(a)
        rb = by_group.get(b) or by_policy.get(b)
        for name, recs in ((a, ra), (b, rb)):
            if recs is None:
                raise KeyError(f"compare: {name!r} is neither a group nor a policy id; have groups {sorted(by_group)} "
                               f"and policies {sorted(by_policy)}")
        results.append(compare(a, ra, b, rb, n_boot=n_boot, confidence=confidence, seed=seed))
        seed_level.append(seed_level_comparison(a, ra, b, rb, n_boot=n_boot, confidence=confidence, seed=seed))
    summary["comparisons"] = results
    summary["seed_level"] = seed_level
    summary["by_suite"] = by_suite(records, confidence)
    summary["robustness"] = robustness_rows(summary["by_suite"])
    return summary


def _pct(x: float | None) -> str:
    return "-" if x is None or (isinstance(x, float) and np.isnan(x)) else f"{100 * x:.2f}"


def to_markdown(summary: dict[str, Any]) -> str:
    c = int(100 * summary["confidence"])
    rule = ("counted as failures, as OpenVLA-OFT counts them" if summary.get("crash_mode", "failure") == "failure"
            else "excluded from rates")
    lines = ["# LIBERO evaluation report", "",
             f"{summary['records']} episode records, {summary['crashes']} crashes ({rule}).", "",
             "## Mean over runs (run = policy x eval seed)", "",
             f"| group | runs | episodes | mean ± std (%) | {c}% bootstrap CI (runs, tasks) | crashes |",
             "|---|---|---|---|---|---|"]
    for g, s in summary["groups"].items():
        std = "-" if s["std"] is None else f"{100 * s['std']:.2f}"
        lo, hi = s["bootstrap_ci"]
        lines.append(f"| {g} | {len(s['runs'])} | {s['episodes']} | {_pct(s['mean'])} ± {std} | [{_pct(lo)}, {_pct(hi)}] | {s['crashes']} |")
    lines += ["", "## Per policy", "", f"| policy | group | training seed | episodes | success (%) | {c}% Wilson CI | crashes |",
              "|---|---|---|---|---|---|---|"]
    for p, s in summary["policies"].items():
        lo, hi = s["wilson"]
        lines.append(f"| {p} | {s['group']} | {s['training_seed']} | {s['n']} | {_pct(s['rate'])} | [{_pct(lo)}, {_pct(hi)}] | {s['crashes']} |")
    tasks = sorted({t for s in summary["groups"].values() for t in s["by_task"]}, key=lambda t: (t.split("/")[0], int(t.split("/")[1])))
    if tasks:
        groups = list(summary["groups"])
        lines += ["", "## Per task (mean over runs, %; crashes in brackets)", "", "| task | " + " | ".join(groups) + " |",
                  "|---|" + "---|" * len(groups)]
        for t in tasks:
            name = next((s["by_task"][t]["name"] for s in summary["groups"].values() if t in s["by_task"]), None)
            cells = [_task_cell(summary["groups"][g]["by_task"].get(t, {})) for g in groups]
            lines.append(f"| {t} {name or ''} | " + " | ".join(cells) + " |")
    if summary["comparisons"]:
        lines += ["", "## Paired comparisons", "",
                  f"| A | B | pairs | A only | B only | diff (points) | {c}% CI | McNemar p | verdict |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for cmp in summary["comparisons"]:
            if not cmp.get("pairs"):
                lines.append(f"| {cmp['a']} | {cmp['b']} | 0 | - | - | - | - | - | not comparable |")
                continue
            lo, hi = cmp["diff_ci"]
            verdict = "significant" if cmp["significant"] else "not significant"
            lines.append(f"| {cmp['a']} | {cmp['b']} | {cmp['pairs']} | {cmp['a_only']} | {cmp['b_only']} | "
                         f"{100 * cmp['diff']:+.2f} | [{100 * lo:+.2f}, {100 * hi:+.2f}] | {cmp['mcnemar_p']:.3g} | {verdict} |")
        lines += [""] + [f"* {cmp['statement']}." for cmp in summary["comparisons"]]
    lines += _seed_level_markdown(summary.get("seed_level") or [])
    lines += robustness_markdown(summary.get("by_suite") or {}, summary["confidence"])
    return "\n".join(lines) + "\n"


def _task_cell(cell: dict[str, Any]) -> str:
    return f"{_pct(cell.get('mean'))} ({cell.get('crashes', 0)})" if cell else "-"


def _seed_level_markdown(items: list[dict[str, Any]]) -> list[str]:
    if not items:
        return []
    lines = ["", "## Head comparisons over training seeds (hierarchical bootstrap)", "",
             "McNemar (above) answers: do *these particular trained policies* differ on these episodes? "
             "The hierarchical bootstrap (seeds, then tasks, then episodes) answers: is *the head* better, over "
             "training seeds? Only the second speaks for a re-trained model.", ""]
    for s in items:
        lines.append(f"* {s['statement']}.")
        if s.get("power"):
            lines.append(f"  Power: {s['power']['statement']}.")
    return lines


def plot(summary: dict[str, Any], path: str | Path) -> str:
    """Group means with bootstrap-CI error bars and the runs as dots; per-task means beside."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = list(summary["groups"])
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.5), gridspec_kw={"width_ratios": [1, 2.2]})
    means = [100 * (summary["groups"][g]["mean"] or 0.0) for g in groups]
    cis = [summary["groups"][g]["bootstrap_ci"] for g in groups]
    err = np.array([[max(0.0, m - 100 * lo) if not np.isnan(lo) else 0.0 for m, (lo, _) in zip(means, cis)],
                    [max(0.0, 100 * hi - m) if not np.isnan(hi) else 0.0 for m, (_, hi) in zip(means, cis)]])
    x = np.arange(len(groups))
    ax1.bar(x, means, yerr=err, capsize=5, color="tab:blue", alpha=0.7)
    for i, g in enumerate(groups):
        ys = [100 * r["rate"] for r in summary["groups"][g]["runs"]]
        ax1.scatter(np.full(len(ys), i), ys, color="k", s=12, zorder=3)
    ax1.set_xticks(x, groups, rotation=20)
    ax1.set_ylabel("success rate (%)")
    ax1.set_ylim(0, 105)
    ax1.set_title(f"mean over runs, {int(100 * summary['confidence'])}% bootstrap CI")
    tasks = sorted({t for g in groups for t in summary["groups"][g]["by_task"]},
                   key=lambda t: (t.split("/")[0], int(t.split("/")[1])))
    width = 0.8 / max(1, len(groups))
    for i, g in enumerate(groups):
        bt = summary["groups"][g]["by_task"]
        ax2.bar(np.arange(len(tasks)) + i * width, [100 * (bt.get(t, {}).get("mean") or 0.0) for t in tasks],
                width, label=g)
    ax2.set_xticks(np.arange(len(tasks)) + 0.4 - width / 2, [t.split("/")[1] for t in tasks])
    ax2.set_xlabel("task id")
    ax2.set_ylim(0, 105)
    ax2.set_title("per task (mean over runs)")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(str(path), dpi=120)
    plt.close(fig)
    return str(path)


def write_report(paths: Iterable[str | Path], out_dir: str | Path, stem: str = "summary",
                 comparisons: list[tuple[str, str]] | None = None, n_boot: int = 2000,
                 crashes: str = "failure") -> dict[str, str]:
    """Read episode files, write ``<stem>.json``, ``<stem>.md`` and ``<stem>.png`` into ``out_dir``."""
    records, merge = load_records(paths)
    summary = summarize(records, comparisons, n_boot=n_boot, crashes=crashes)
    summary["inputs"] = merge
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = {"json": str(out / f"{stem}.json"), "markdown": str(out / f"{stem}.md"), "plot": str(out / f"{stem}.png")}
    Path(files["json"]).write_text(json.dumps(summary, indent=2))
    md = to_markdown(summary)
    if merge["conflicts"]:
        md += f"\n**{len(merge['conflicts'])} conflicting duplicate records** (same episode, different outcome); see the JSON.\n"
    Path(files["markdown"]).write_text(md)
    plot(summary, files["plot"])
    return files
