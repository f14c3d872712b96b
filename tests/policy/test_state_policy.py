"""The privileged-state condition end to end: trained by the training loop, an ordinary policy directory,
loaded by the harness's loader, answering the harness's batch (robot proprio + privileged object poses)
exactly as it answers the training rows of the same states."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tests.data.test_data_object_state import FILE, NAMES, random_states, write_state_file
from vla_lie_head.backbone import BackboneConfig
from vla_lie_head.data.object_state import POSE_DIM
from vla_lie_head.training import POLICY_DIR, read_metrics, train
from vla_lie_head.training.config import build_train_config

pytest.importorskip("mujoco")

STATE_OVERRIDES = {
    "policy.backbone.name": "state-mlp",
    "policy.backbone.use_lora": False,
    "policy.backbone.state_hidden_dim": 32,
    "policy.backbone.state_num_layers": 2,
    "optim.batch_size": 8,
    "optim.warmup_steps": 0,
    "run.log_every": 1,
    "run.eval_every": 0,
    "run.save_every": 0,
    "run.progress_bar": False,
    "run.tensorboard": False,
    "loader.make_demo_if_missing": False,
    "heads.lie.num_inference_steps": 3,
}


def state_config(data_dir, out, head: str, steps: int, **extra):
    over = {**STATE_OVERRIDES, "data.data_dir": str(data_dir), "run.output_dir": str(out), "optim.max_steps": steps,
            **extra}
    return build_train_config(head=head, overrides=[f"{k}={v}" for k, v in over.items()])


@pytest.fixture(scope="module")
def state_data(tmp_path_factory):
    root = tmp_path_factory.mktemp("state") / "data"
    root.mkdir()
    write_state_file(root / FILE, T=24, demos=4)
    return root


@pytest.mark.parametrize("head", ["l1", "lie"])
def test_a_state_policy_trains_saves_and_answers_the_harness_batch(state_data, tmp_path, head):
    from libero_eval.policies import load_policy

    cfg = state_config(state_data, tmp_path, head, steps=30)
    assert cfg.data.observation == "state"
    result = train(cfg)
    losses = [r["loss"] for r in read_metrics(result.run_dir) if r["split"] == "train"]
    assert np.mean(losses[-2:]) < np.mean(losses[:2])  # it learns (the data's actions are noise: no more to ask)
    loaded = load_policy(str(result.run_dir / POLICY_DIR))
    policy = loaded.policy
    assert policy.needs_privileged_state and not policy.needs_images
    assert policy.config.backbone.state_objects == NAMES and policy.config.proprio_dim == 8 + POSE_DIM * len(NAMES)

    states, live = random_states(3, seed=99)
    robot = np.random.default_rng(0).normal(size=(3, 8)).astype(np.float32)
    batch = {"images": np.zeros((3, 2, 16, 16, 3), np.uint8), "proprio": robot,  # the harness's stale frames
             "instruction": ["put both"] * 3, "noise_seed": [1, 2, 3],
             "privileged": [{"objects": o} for o in live]}
    chunks = policy.predict_action_chunk(batch)
    assert chunks.shape == (3, 8, 7) and np.isfinite(chunks).all()
    # the same states as training rows (poses read from the stored states) give the same chunks
    from vla_lie_head.data.object_state import poses_from_states
    from tests.data.test_data_object_state import SCENE_XML

    _, poses = poses_from_states(states, SCENE_XML)
    rows = torch.as_tensor(np.concatenate([robot, poses.astype(np.float32)], axis=1))
    again = policy.predict_chunk(None, rows, ["put both"] * 3, seeds=[1, 2, 3]).numpy()
    np.testing.assert_allclose(chunks, again, atol=1e-5)
    with pytest.raises(ValueError, match="no privileged simulator state"):
        policy.predict_action_chunk({k: v for k, v in batch.items() if k != "privileged"})


def test_the_state_encoder_is_trained_in_full_and_sized_by_its_objects():
    with pytest.raises(ValueError, match="use_lora: false"):
        BackboneConfig(name="state-mlp")
    with pytest.raises(ValueError, match="make 26"):
        BackboneConfig(name="state-mlp", use_lora=False, state_objects=NAMES, proprio_dim=8)
    with pytest.raises(ValueError, match="data.observation is 'images'"):
        state_config("x", "y", "l1", 1, **{"data.observation": "images"})
