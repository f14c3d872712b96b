#!/usr/bin/env python
"""Record the scripted expert's demos from fresh LIBERO placements, in LIBERO's raw layout (no images).

One command records every task; the same command (whatever --workers) writes the same demos, and rerun
after a crash it resumes (libero_eval/scripted/record.py). The regenerator replays them and renders the
cameras (docs/anchors.md, "Scripted demos"):

  MUJOCO_GL=egl python scripts/record_scripted_demos.py --suite libero_10 --tasks 0 1 7 \
      --demos-per-task 50 --workers 2 --out data/libero_scripted/raw
  MUJOCO_GL=egl python scripts/regenerate_libero_dataset.py --suite libero_10 --tasks 0 1 7 --resolution 128 \
      --raw-dir data/libero_scripted/raw --target-dir data/libero_scripted/regenerated
"""

from __future__ import annotations

import argparse
import json
import logging
import sys

from libero_eval.scripted.record import RecordConfig, record_demos


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--suite", required=True)
    p.add_argument("--tasks", nargs="+", required=True, help="task ids or names the expert knows")
    p.add_argument("--demos-per-task", type=int, default=50, help="successful demos to keep per task")
    p.add_argument("--max-attempts", type=int, default=None,
                   help="attempts per task at most (default: 2 x demos-per-task + 10)")
    p.add_argument("--record-seed", type=int, default=0, help="placements and choices of every attempt derive from it")
    p.add_argument("--workers", type=int, default=1, help="simulator processes (the output does not depend on it)")
    p.add_argument("--execution-noise", type=float, default=0.0,
                   help="DART: execute the expert's action plus Gaussian noise of this sigma per motion dimension "
                        "(action units; 0.05 m, 0.5 rad per unit), keep its clean action as expert_actions "
                        "(libero_eval/scripted/execution_noise.py); default 0: none")
    p.add_argument("--noise-hold", type=int, default=8, help="steps each perturbation is held for (default 8)")
    p.add_argument("--takeover-policy", nargs="+", default=[], metavar="DIR",
                   help="DAgger: privileged-state policy directories; attempt k's first steps are driven by the "
                        "k-th (cyclically), the expert labels every state and finishes the task "
                        "(libero_eval/scripted/takeover.py)")
    p.add_argument("--takeover-max-chunks", type=int, default=40,
                   help="the policy drives 1 .. this many chunks of 8 steps, drawn per attempt (default 40)")
    p.add_argument("--out", required=True, help="directory for <task>_demo.hdf5 and scripted_metainfo.json")
    a = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    try:
        cfg = RecordConfig(a.suite, tuple(a.tasks), a.out, a.demos_per_task, a.max_attempts, a.record_seed, a.workers,
                           a.execution_noise, a.noise_hold, tuple(a.takeover_policy), a.takeover_max_chunks)
        report = record_demos(cfg)
    except (ValueError, KeyError, FileNotFoundError, FileExistsError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(json.dumps(report, indent=2, default=str))
    if report["short"]:
        print(f"error: fewer than {a.demos_per_task} demos within {cfg.attempt_cap} attempts: {report['short']}",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
