"""Results by suite and the LIBERO-PRO robustness table: base suite vs each of its perturbations.

A LIBERO-PRO suite ``<base>_<perturbation>`` holds the same tasks as ``<base>`` with object
positions swapped (``swap``), objects replaced (``object``), instructions reworded (``lan``) or the
task changed (``task``). Per head (group) the table shows the success rate on the base suite and
on each perturbed one, with Wilson intervals over the pooled episodes, and the drop from the base.
Published anchor: OpenVLA-OFT drops from ~93% to ~0% on libero_10 under position swaps (LIBERO-PRO).
"""

from __future__ import annotations

from collections import defaultdict
from typing import Any

from .results import crashed, is_crash
from .stats import wilson_interval
from .suites import PRO_PERTURBATIONS, split_suite


def by_suite(records: list[dict[str, Any]], confidence: float = 0.95) -> dict[str, dict[str, dict[str, Any]]]:
    """group -> suite -> {n, successes, rate, wilson, crashes, base, perturbation}; the records as scored
    (``results.scored``: crashes as failures, or left out), every crash counted in ``crashes``."""
    cells: dict[tuple[str, str], list[bool]] = defaultdict(list)
    crash_counts: dict[tuple[str, str], int] = defaultdict(int)
    for r in records:
        cell = (str(r.get("group") or r["policy_id"]), r["suite"])
        crash_counts[cell] += crashed(r)
        if not is_crash(r):
            cells[cell].append(bool(r["success"]))
    out: dict[str, dict[str, dict[str, Any]]] = defaultdict(dict)
    for (group, suite), v in sorted(cells.items()):
        try:
            base, pert = split_suite(suite)
        except ValueError:  # a suite this version does not know (older records): shown, not grouped
            base, pert = suite, None
        k, n = sum(v), len(v)
        lo, hi = wilson_interval(k, n, confidence)
        out[group][suite] = {"n": n, "successes": k, "rate": k / n, "wilson": [lo, hi],
                             "crashes": crash_counts[(group, suite)], "base": base, "perturbation": pert}
    return dict(out)


def robustness_rows(table: dict[str, dict[str, dict[str, Any]]]) -> list[dict[str, Any]]:
    """One row per (group, base suite) that has at least one perturbed suite."""
    rows = []
    for group, suites in table.items():
        bases = sorted({s["base"] for s in suites.values() if s["perturbation"] is not None})
        for base in bases:
            row: dict[str, Any] = {"group": group, "base_suite": base, "base": suites.get(base), "perturbed": {}}
            for pert in PRO_PERTURBATIONS:
                cell = suites.get(f"{base}_{pert}")
                if cell is not None:
                    drop = cell["rate"] - row["base"]["rate"] if row["base"] else None
                    row["perturbed"][pert] = {**cell, "drop": drop}
            rows.append(row)
    return rows


def _cell(c: dict[str, Any] | None) -> str:
    if not c:
        return "-"
    lo, hi = c["wilson"]
    drop = c.get("drop")
    tail = f", {100 * drop:+.1f}" if drop is not None else ""
    return f"{100 * c['rate']:.1f} [{100 * lo:.1f}, {100 * hi:.1f}] (n={c['n']}, crashes {c.get('crashes', 0)}{tail})"


def robustness_markdown(table: dict[str, dict[str, dict[str, Any]]], confidence: float = 0.95) -> list[str]:
    """Markdown lines: a by-suite table, then the robustness table (empty list if nothing to show)."""
    if not table:
        return []
    c = int(round(100 * confidence))
    lines = ["", "## By suite", "", f"| group | suite | episodes | success (%) | {c}% Wilson CI | crashes |",
             "|---|---|---|---|---|---|"]
    for group, suites in table.items():
        for suite, s in suites.items():
            lo, hi = s["wilson"]
            lines.append(f"| {group} | {suite} | {s['n']} | {100 * s['rate']:.2f} | [{100 * lo:.2f}, {100 * hi:.2f}] | "
                         f"{s.get('crashes', 0)} |")
    rows = robustness_rows(table)
    if rows:
        lines += ["", f"## LIBERO-PRO robustness (success %, {c}% Wilson CI, episodes, change from base in points)", "",
                  "| group | base suite | base | " + " | ".join(PRO_PERTURBATIONS) + " |",
                  "|---|---|---|" + "---|" * len(PRO_PERTURBATIONS)]
        for r in rows:
            cells = [_cell(r["perturbed"].get(p)) for p in PRO_PERTURBATIONS]
            lines.append(f"| {r['group']} | {r['base_suite']} | {_cell(r['base'])} | " + " | ".join(cells) + " |")
        lines += ["", "Published anchor: OpenVLA-OFT falls from ~93% to ~0% on libero_10 under position swaps "
                      "(LIBERO-PRO paper)."]
    return lines
