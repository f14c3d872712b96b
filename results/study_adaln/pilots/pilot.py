"""Pilot: one (task, head, seed) of a study config (+ overrides), printing the key metrics as one JSON line.

python results/study_adaln/pilots/pilot.py <config> <task> <head> <seed> [key=value ...]
"""
import json
import sys
import time

import torch

torch.set_num_threads(1)
from vla_lie_head.study.config import load_study_config  # noqa: E402
from vla_lie_head.study.evaluate import evaluate_policy, make_test_set  # noqa: E402
from vla_lie_head.study.runner import effective_configs, head_settings  # noqa: E402
from vla_lie_head.study.train import train_run  # noqa: E402


def main(argv: list[str], label: str = "") -> None:
    """Train and measure ``argv = [config, task, head, seed, key=value ...]``; ``label`` names a pilot variant."""
    if len(argv) < 4 or not argv[3].isdigit():
        sys.exit(f"usage: {sys.argv[0]} <config> <task> <head> <seed> [key=value ...] (got {argv})")
    config, task_name, head, seed = argv[0], argv[1], argv[2], int(argv[3])
    cfg = load_study_config(config, argv[4:])
    train, ev, _, _ = effective_configs(cfg, False)
    task = cfg.task_configs.build(task_name)
    t0 = time.perf_counter()
    policy, curve = train_run(task, head, seed, train, head_settings(cfg, task_name))
    m = evaluate_policy(policy, task, make_test_set(task, ev), ev, seed)
    keys = ["energy_distance", "coverage", "mode_weight_error", "precision"]
    out = {k: round(m[k], 4) for k in keys}
    out["val_last"] = [round(c["val_energy"], 4) for c in curve[-5:]]
    out["seconds"] = round(time.perf_counter() - t0, 1)
    print(config, task_name, head, seed, *([label] if label else []), " ".join(argv[4:]), json.dumps(out), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
