"""The committed study results are complete: every report's per-seed numbers come from run files in git.

Why: the reports (docs/results.md, results/*/summary.md) are written from ``<dir>/runs/<task>/<head>-seed<k>.json``;
a run file left out of git (an ignore pattern once hid 17 of them) makes the report unreproducible from the
repository with ``--set study.report_only=true``.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
STUDY_DIRS = sorted(p.parent for p in (REPO / "results").glob("study*/study.json"))


@pytest.mark.parametrize("out_dir", STUDY_DIRS, ids=lambda p: p.name)
def test_every_reported_seed_has_its_run_file(out_dir):
    report = json.loads((out_dir / "study.json").read_text())
    assert not report["quick"]
    for task, section in report["tasks"].items():
        for head, values in section["per_seed"]["energy_distance"].items():
            runs = sorted((out_dir / "runs" / task).glob(f"{head}-seed*.json"))
            assert len(runs) == len(values), f"{out_dir.name}/{task}/{head}: {len(runs)} run files, {len(values)} reported"
            stored = sorted(json.loads(p.read_text())["metrics"]["energy_distance"] for p in runs)
            assert stored == pytest.approx(sorted(values), rel=1e-12, abs=0), f"{out_dir.name}/{task}/{head}"


def test_the_study_dirs_exist():
    assert {p.name for p in STUDY_DIRS} >= {"study", "study_1000steps", "study_first_run"}
