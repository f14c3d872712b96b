"""Sixth pilot: ``pilot.py`` with delta's observation also carrying each mode's rotation matrix.

python results/study_adaln/pilots/pilot_obs_rotations.py <config> <head> <seed> [key=value ...]

The study's delta observation holds the two modes as twists ``(omega_k, v_k)`` and the first weight (13 numbers);
here it also holds ``vec exp(omega_k)`` for both modes (18 more), so that every geometry's own coordinates of the
mode centres are a linear function of what the head is given. Pilot-local: the study's task is unchanged.
"""
import json
import sys
import time

import numpy as np
import torch

torch.set_num_threads(1)
from vla_lie_head.geometry import so3_exp  # noqa: E402
from vla_lie_head.study.config import load_study_config  # noqa: E402
from vla_lie_head.study.evaluate import evaluate_policy, make_test_set  # noqa: E402
from vla_lie_head.study.runner import effective_configs, head_settings  # noqa: E402
from vla_lie_head.study.task_base import Scenes  # noqa: E402
from vla_lie_head.study.task_delta import DeltaTask  # noqa: E402
from vla_lie_head.study.train import train_run  # noqa: E402


class DeltaWithRotations(DeltaTask):
    obs_dim = DeltaTask.obs_dim + 18

    def draw_scenes(self, n: int, rng: np.random.Generator) -> Scenes:
        scenes = super().draw_scenes(n, rng)
        R = so3_exp(torch.as_tensor(scenes.params["modes"][..., 0:3])).numpy().reshape(n, 18)
        return Scenes(np.concatenate([scenes.obs, R], -1).astype(np.float32), scenes.params)


config, head, seed = sys.argv[1], sys.argv[2], int(sys.argv[3])
cfg = load_study_config(config, sys.argv[4:])
train, ev, _, _ = effective_configs(cfg, False)
task = DeltaWithRotations(cfg.task_configs.delta)
t0 = time.perf_counter()
policy, curve = train_run(task, head, seed, train, head_settings(cfg, "delta"))
m = evaluate_policy(policy, task, make_test_set(task, ev), ev, seed)
out = {k: round(m[k], 4) for k in ["energy_distance", "coverage", "mode_weight_error", "precision"]}
out["val_last"] = [round(c["val_energy"], 4) for c in curve[-5:]]
out["seconds"] = round(time.perf_counter() - t0, 1)
print(config, "delta+rotations", head, seed, " ".join(sys.argv[4:]), json.dumps(out), flush=True)
