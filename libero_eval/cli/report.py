"""``vla-report`` / ``scripts/report.py``: a report from episode files.

Per-task and overall rates, mean ± std over seeds, confidence intervals, paired tests.

  vla-report runs/eval/*/episodes.jsonl --out runs/eval/report
  vla-report a.jsonl b.jsonl --merge-to runs/eval/episodes.jsonl --compare lie l1 --out runs/eval/report
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

from vla_lie_head.cli.common import one_line_errors

from ..results import CRASH_MODES, merge_files, read_records


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="vla-report", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("episodes", nargs="+", help="episode files (jsonl); several are merged (shards)")
    p.add_argument("--out", required=True, help="directory for summary.{json,md,png}")
    p.add_argument("--stem", default="summary", help="file names <stem>.{json,md,png} (default: summary)")
    p.add_argument("--compare", nargs=2, action="append", metavar=("A", "B"),
                   help="groups or policy ids to compare (repeatable; default: every pair of groups)")
    p.add_argument("--merge-to", help="also write the merged, deduplicated episodes here")
    p.add_argument("--bootstrap", type=int, default=2000, help="bootstrap replicates (default: 2000)")
    p.add_argument("--crashes", choices=CRASH_MODES, default="failure",
                   help="an episode that crashed: a failure (default; OpenVLA-OFT's rule) or left out of the rates "
                        "(exclude); the crash count is shown beside every rate either way")
    return p


def _merge(inputs: list[str], target: str) -> list[str]:
    rep = merge_files(inputs, target)
    print(f"merged {rep.inputs} -> {target}: {rep.merged} episodes, {rep.duplicates} duplicates, "
          f"{rep.superseded_crashes} crashes superseded, {len(rep.conflicts)} conflicts")
    for c in rep.conflicts:
        print(f"CONFLICT {json.dumps(c)}", file=sys.stderr)
    return [target]


def main(argv: list[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")

    def body() -> int:
        inputs = a.episodes
        for path in inputs:
            if not Path(path).is_file():
                raise FileNotFoundError(f"{path}: no such episode file")
        if not any(read_records(path) for path in inputs):
            raise ValueError(f"no episode records in {', '.join(inputs)}: nothing to report")
        if a.merge_to:
            inputs = _merge(inputs, a.merge_to)
        compare = [tuple(c) for c in a.compare] if a.compare else None
        from ..report import write_report  # numpy, scipy's statistics, matplotlib: not for --help

        files = write_report(inputs, a.out, a.stem, compare, a.bootstrap, crashes=a.crashes)
        print(Path(files["markdown"]).read_text())
        print(json.dumps(files, indent=2))
        return 0

    return one_line_errors("", body, (ValueError, KeyError, FileNotFoundError))
