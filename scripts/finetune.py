#!/usr/bin/env python
"""Fine-tune a VLA policy (the ``vla-finetune`` command; ``--help`` lists the options).

A thin wrapper so that ``accelerate launch scripts/finetune.py ...`` works; the command is
``vla_lie_head.cli.finetune``.
"""

from vla_lie_head.cli.finetune import main

if __name__ == "__main__":
    raise SystemExit(main())
