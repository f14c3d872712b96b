#!/usr/bin/env python
"""Serve one policy over openpi's websocket protocol (the ``vla-serve`` command; ``--help`` lists the options).

  python scripts/serve_policy.py runs/lie-seed0/policy --port 8000
  python scripts/eval_libero.py --policy ws://127.0.0.1:8000 --tasks 0 --trials-per-task 2
"""

from libero_eval.remote.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
