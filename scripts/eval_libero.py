#!/usr/bin/env python
"""Evaluate policies on LIBERO (the ``vla-eval`` command; ``--help`` lists the options).

A thin wrapper; the command is ``libero_eval.cli.evaluate``.
"""

from libero_eval.cli.evaluate import build_config, main, parse_args, result_lines  # noqa: F401

if __name__ == "__main__":
    raise SystemExit(main())
