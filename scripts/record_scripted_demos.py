#!/usr/bin/env python
"""Record the scripted expert's rollouts as LIBERO-layout demo files (released layout, 128 px).

  MUJOCO_GL=egl python scripts/record_scripted_demos.py --suite libero_object --tasks 0 --trials 0 1 \
      --out runs/scripted_demos/raw
  MUJOCO_GL=egl python scripts/regenerate_libero_dataset.py --suite libero_object --tasks 0 \
      --raw-dir runs/scripted_demos/raw --target-dir runs/scripted_demos/regenerated
"""

from __future__ import annotations

import argparse
import json
import logging
import sys

from libero_eval.scripted.record import record_demos


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--suite", required=True)
    p.add_argument("--tasks", nargs="+", required=True, help="task ids or names the expert knows")
    p.add_argument("--trials", type=int, nargs="+", default=[0], help="initial-state indices to roll out")
    p.add_argument("--out", required=True, help="directory for <task>_demo.hdf5")
    p.add_argument("--resolution", type=int, default=128, help="camera size (LIBERO's released demos: 128)")
    a = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    try:
        report = record_demos(a.suite, a.tasks, a.trials, a.out, a.resolution)
    except (ValueError, KeyError, FileNotFoundError, FileExistsError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(json.dumps(report, indent=2, default=str))
    return 0 if report["kept"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
