"""How far the episodes got: the task's BDDL goal predicates met at the end of each episode, per policy.

Why: a LIBERO-Long task is a conjunction ("put both the alphabet soup and the tomato sauce in the basket"), and a
success rate of 10% says nothing about whether the other 90% placed one object or none. Each episode record
carries ``goals`` (predicate -> held in the final state; ``env.EpisodeOutcome``), evaluated by LIBERO's own
predicate code; records written before that field existed are counted as unknown, never as zero.

``python -m libero_eval.goal_progress results/.../episodes/*/episodes.jsonl`` prints one table row per policy.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from .results import latest_by_key, read_records


def goal_progress(records: Iterable[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per ``policy_id``: episodes, those with goals recorded, the count of episodes by goals met
    (``met_counts[k]`` = episodes with exactly k of the task's n goals), each predicate's rate, and the success
    rate over the same episodes (which equals the share with all n goals met for records of one task)."""
    by_policy: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for rec in latest_by_key(records).values():
        by_policy[rec["policy_id"]].append(rec)
    out: dict[str, dict[str, Any]] = {}
    for pid, recs in sorted(by_policy.items()):
        known = [r for r in recs if isinstance(r.get("goals"), dict) and r["goals"]]
        n_goals = max((len(r["goals"]) for r in known), default=0)
        counts = [0] * (n_goals + 1)
        per_goal: dict[str, list[bool]] = defaultdict(list)
        for r in known:
            counts[sum(bool(v) for v in r["goals"].values())] += 1
            for name, held in r["goals"].items():
                per_goal[name].append(bool(held))
        out[pid] = {
            "group": recs[0].get("group"),
            "episodes": len(recs),
            "with_goals": len(known),
            "num_goals": n_goals,
            "met_counts": counts,
            "goal_rates": {k: sum(v) / len(v) for k, v in sorted(per_goal.items())},
            "success_rate": (sum(bool(r.get("success")) for r in known) / len(known)) if known else None,
        }
    return out


def markdown(progress: dict[str, dict[str, Any]]) -> str:
    """One row per policy: episodes by the number of goals met, and each goal's rate."""
    lines = ["| policy | group | episodes (with goals) | episodes by goals met (0, 1, ...) | per goal |",
             "|---|---|---|---|---|"]
    for pid, p in progress.items():
        rates = ", ".join(f"{k.split()[1] if len(k.split()) > 1 else k} {v:.0%}" for k, v in p["goal_rates"].items())
        lines.append(f"| {pid} | {p['group'] or '-'} | {p['episodes']} ({p['with_goals']}) | "
                     f"{' / '.join(map(str, p['met_counts'])) or '-'} | {rates or '-'} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("records", nargs="+", help="episodes.jsonl files")
    ap.add_argument("--json", action="store_true", help="print JSON instead of a markdown table")
    args = ap.parse_args(argv)
    records = [r for path in args.records for r in read_records(Path(path))]
    progress = goal_progress(records)
    print(json.dumps(progress, indent=1) if args.json else markdown(progress))


if __name__ == "__main__":
    main()
