"""The privileged-state condition in the real LIBERO simulator (issue 23, condition a).

* The object poses a policy is trained on (read from stored flattened states through the model XML) are the
  poses the harness hands it in the simulator (MuJoCo's bodies), in a real LIBERO scene.
* A state policy directory is evaluated by the unmodified ``eval_libero.py``: the harness attaches the
  privileged state and renders no camera because the policy asks for it, nothing else.

Costs (loaded 2-core CPU): one environment and reset in-process, one evaluation episode of 16 steps.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("libero.libero")

from libero_eval.env import EpisodeSpec, TaskEnv  # noqa: E402
from libero_eval.suites import select_tasks  # noqa: E402
from vla_lie_head.data.object_state import poses_from_privileged, poses_from_states  # noqa: E402

pytestmark = pytest.mark.sim
ROOT = Path(__file__).resolve().parents[2]
SUITE, TASK = "libero_10", 0  # put both the alphabet soup and the tomato sauce in the basket


@pytest.fixture(scope="module")
def scene():
    """One reset of the task's first official initial state: (objects, flattened state, model XML)."""
    env = TaskEnv(select_tasks(SUITE, [TASK])[0], resolution=64)
    try:
        env.reset_to(0, 0)
        state = env.privileged_state(EpisodeSpec(0, SUITE, TASK, 0, 16), 0)
        return state["objects"], env.sim_state(), env.env.env.sim.model.get_xml()
    finally:
        env.close()


def test_stored_states_give_the_poses_the_harness_reads_in_a_libero_scene(scene):
    objects, flat, xml = scene
    names, poses = poses_from_states(flat[None], xml)
    assert {"alphabet_soup_1", "tomato_sauce_1", "basket_1"} <= set(names) <= set(objects)
    np.testing.assert_allclose(poses[0], poses_from_privileged(objects, names), atol=1e-9)


def test_the_harness_evaluates_a_state_policy_directory_blind(scene, tmp_path):
    import torch

    from vla_lie_head.contract import OBJECT_POSE_DIM, PROPRIO_DIM
    from vla_lie_head.normalization import DatasetStatistics, DimensionStatistics
    from vla_lie_head.policy import PolicyConfig, VLAPolicy

    objects, flat, xml = scene
    names, _ = poses_from_states(flat[None], xml)
    dim = PROPRIO_DIM + OBJECT_POSE_DIM * len(names)
    rng = np.random.default_rng(0)
    stats = DatasetStatistics(
        action=DimensionStatistics.from_samples(rng.uniform(-1, 1, (64, 7)), mask=np.array([True] * 6 + [False])),
        proprio=DimensionStatistics.from_samples(rng.normal(size=(64, dim))), num_transitions=64, num_trajectories=1,
        name="scene")
    cfg = PolicyConfig(backbone={"name": "state-mlp", "use_lora": False, "state_objects": names, "proprio_dim": dim,
                                 "state_hidden_dim": 16, "state_num_layers": 1},
                       head={"name": "l1", "hidden_dim": 16, "num_blocks": 1})
    torch.manual_seed(0)
    VLAPolicy(cfg, stats).save_pretrained(tmp_path / "t0-l1-seed0" / "policy")
    out = tmp_path / "eval"
    r = subprocess.run([sys.executable, str(ROOT / "scripts/eval_libero.py"), "--policy",
                        str(tmp_path / "t0-l1-seed0" / "policy"), "--suite", SUITE, "--tasks", str(TASK),
                        "--trials-per-task", "1", "--max-steps", "16", "--workers", "1", "--out", str(out),
                        "--no-progress"], capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    (record,) = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    assert record["policy_id"] == "t0-l1-seed0" and record["error"] is None and record["steps"] == 16
