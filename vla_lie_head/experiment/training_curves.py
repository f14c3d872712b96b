"""The closed loop's validation curves, kept in the results beside the episodes (``validation_curves.json``).

The training table and the learning-curve figure of ``docs/results_libero.md`` cover every cell trained so
far, block after block, but run directories are scratch (``runs/``, not in git, often deleted between
sessions). So each curve is copied into this ledger when its run ends, and read back from it when the run
directory is gone; regenerating the document after a later block then loses no earlier cell's numbers.

An entry is ``{"step": [...], "val/action_l1": [...]}`` (every validation of the run), or, for cells whose run
directory was deleted before the ledger existed, the summary the document had printed, transcribed with its
source: ``{"summary": {"first", "last", "steps", "change"}, "source": ..., "figure": ...}``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from vla_lie_head.utils.atomic import update_json_file

CURVES_FILE = "validation_curves.json"
METRIC = "val/action_l1"


def read_ledger(path: Path) -> dict[str, dict[str, Any]]:
    if not path.is_file():
        return {}
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not valid JSON ({e}); the closed loop's validation-curve ledger") from e


def write_entry(path: Path, name: str, entry: dict[str, Any]) -> None:
    """Add or replace one cell's entry, atomically and under a lock (a crash keeps every earlier entry; blocks
    run side by side keep each other's)."""
    update_json_file(path, lambda data: {**data, name: entry}, "the closed loop's validation-curve ledger", indent=1)


def curve_from_run(run_dir: Path) -> dict[str, list] | None:
    """Every validation of a finished run, from its metrics log; None when the run left none."""
    from vla_lie_head.training import read_metrics

    rows = [r for r in read_metrics(run_dir) if r.get("split") == "val" and METRIC in r]
    if not rows:
        return None
    return {"step": [int(r["step"]) for r in rows], METRIC: [float(r[METRIC]) for r in rows]}


def keep_curve(ledger: Path, name: str, run_dir: Path) -> dict[str, list] | None:
    """Copy a finished run's curve into the ledger (once the run directory is gone it cannot be had again)."""
    curve = curve_from_run(run_dir)
    if curve is not None:
        write_entry(ledger, name, curve)
    return curve


def cell_curve(ledger: Path, name: str, run_dir: Path, trained: bool) -> dict[str, Any] | None:
    """A cell's validation record: its run directory's curve while it exists (kept in the ledger on the way),
    else the ledger's entry; None for a cell not trained yet."""
    if trained:
        entry = read_ledger(ledger).get(name)
        curve = curve_from_run(run_dir)
        if curve is not None:
            if entry != curve:
                write_entry(ledger, name, curve)
            return curve
    return read_ledger(ledger).get(name)


def summary_of(entry: dict[str, Any]) -> dict[str, float] | None:
    """First and last validation error, the last validation's step and the change over the last quarter
    (``study.report.plateau_change``), from a full curve or a transcribed summary."""
    from vla_lie_head.study.report import plateau_change

    if "summary" in entry:
        return dict(entry["summary"])
    values, steps = entry.get(METRIC) or [], entry.get("step") or []
    if not values:
        return None
    rows = [{"step": s, METRIC: v} for s, v in zip(steps, values)]
    return {"first": values[0], "last": values[-1], "steps": steps[-1], "change": plateau_change(rows, key=METRIC)}
