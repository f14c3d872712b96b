#!/usr/bin/env python
"""A report from episode files (the ``vla-report`` command; ``--help`` lists the options).

A thin wrapper; the command is ``libero_eval.cli.report``.
"""

from libero_eval.cli.report import main

if __name__ == "__main__":
    raise SystemExit(main())
