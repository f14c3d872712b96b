#!/usr/bin/env python
"""LIBERO's released demos -> OFT's 256-px no-op-free layout, by replay in the simulator.

Logic in ``vla_lie_head.data.regenerate``. Example (LIBERO-Long):

    MUJOCO_GL=egl python scripts/regenerate_libero_dataset.py --suite libero_10 \
        --raw-dir LIBERO/libero/datasets/libero_10 --target-dir data/libero_10_no_noops
"""

from __future__ import annotations

import argparse
import logging

from vla_lie_head.data.regenerate import RegenerateConfig, configure_headless, regenerate_suite


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--suite", required=True,
                   choices=["libero_spatial", "libero_object", "libero_goal", "libero_10", "libero_90"])
    p.add_argument("--raw-dir", required=True, help="directory of the released <task>_demo.hdf5 files")
    p.add_argument("--target-dir", required=True, help="output directory")
    p.add_argument("--resolution", type=int, default=256)
    p.add_argument("--tasks", type=int, nargs="*", default=None, help="task ids (default: all)")
    p.add_argument("--keep-failed", action="store_true", help="also write demos whose replay fails")
    p.add_argument("--no-cameras", action="store_true",
                   help="render and write no camera frames (a state-only policy's data; ~7x faster on a CPU)")
    a = p.parse_args()
    configure_headless()
    logging.basicConfig(level=logging.INFO, format="%(message)s", force=True)  # robosuite set up the root logger first
    s = regenerate_suite(a.suite, a.raw_dir, a.target_dir,
                         RegenerateConfig(resolution=a.resolution, keep_failed=a.keep_failed,
                                          cameras=not a.no_cameras), a.tasks)
    print(f"{s['kept']}/{s['demos']} demos kept, {s['noops']} no-op actions dropped -> {a.target_dir}")


if __name__ == "__main__":
    main()
