#!/usr/bin/env python
"""The experiment: every head over several seeds, measured (the ``vla-experiment`` command; ``--help``).

A thin wrapper; the command is ``vla_lie_head.cli.experiment``.
"""

from vla_lie_head.cli.experiment import main

if __name__ == "__main__":
    raise SystemExit(main())
