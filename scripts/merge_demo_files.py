#!/usr/bin/env python
"""Merge one task's demo files from several directories into one file (DAgger's aggregated dataset).

  python scripts/merge_demo_files.py --suite libero_10 --tasks 0 \
      --sources data/libero_scripted_dart/regenerated data/libero_scripted_dagger/regenerated \
      --out data/libero_scripted_dagger/aggregated

Each task's ``<task>_demo.hdf5`` of every source directory, in the order given, becomes
``<out>/<task>_demo.hdf5`` (vla_lie_head/data/merge.py: demos renumbered, each naming its origin).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from vla_lie_head.data.merge import merge_demo_files


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--suite", required=True)
    p.add_argument("--tasks", nargs="+", required=True, help="task ids or names")
    p.add_argument("--sources", nargs="+", required=True, help="directories holding <task>_demo.hdf5, merged in order")
    p.add_argument("--out", required=True, help="directory for the merged <task>_demo.hdf5")
    a = p.parse_args(argv)
    from libero_eval.suites import select_tasks

    try:
        reports = [merge_demo_files([Path(s) / f"{t.name}_demo.hdf5" for s in a.sources],
                                    Path(a.out) / f"{t.name}_demo.hdf5")
                   for t in select_tasks(a.suite, list(a.tasks))]
    except (ValueError, KeyError, FileNotFoundError, FileExistsError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(json.dumps(reports, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
