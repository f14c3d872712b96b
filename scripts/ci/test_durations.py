#!/usr/bin/env python
"""Seconds per xdist group from pytest ``--durations=N`` logs -> ``tests/durations.json``.

Why: ``-n 2 --dist loadgroup`` hands whole files (and the Slurm tests as one group) to two workers in
collection order, so a heavy file collected last (tests/training/) leaves one worker idle at the end.
tests/conftest.py sends the groups longest first (longest-processing-time scheduling) using these numbers;
only their order matters, so logs taken on a loaded machine serve, and a group not listed runs after the
listed ones, in collection order.

  python -m pytest -q -n 2 --dist loadgroup --durations=0 > all.log
  python scripts/ci/test_durations.py all.log [cluster.log ...] > tests/durations.json
"""

from __future__ import annotations

import json
import re
import sys
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from tests.xdist_groups import group_of  # noqa: E402  (the rule tests/conftest.py marks the tests with)

LINE = re.compile(r"^\s*([0-9.]+)s (?:call|setup|teardown)\s+(\S+?)::")


def main(logs: list[str]) -> None:
    seconds: dict[str, float] = defaultdict(float)
    for log in logs:
        with open(log, encoding="utf-8") as f:
            for line in f:
                m = LINE.match(line)
                if m:
                    seconds[group_of(m.group(2))] += float(m.group(1))
    ordered = dict(sorted(((g, round(s, 1)) for g, s in seconds.items()), key=lambda kv: -kv[1]))
    json.dump(ordered, sys.stdout, indent=1)
    sys.stdout.write("\n")


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1:])
