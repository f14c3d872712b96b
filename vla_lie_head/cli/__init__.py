"""The console commands (``vla-finetune``, ``vla-experiment``; ``vla-eval`` and ``vla-report`` live in
``libero_eval.cli``). ``scripts/*.py`` are thin wrappers around these ``main`` functions, so a command
behaves the same whether it is installed, run as a script or launched by ``accelerate launch``.
"""
