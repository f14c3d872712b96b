"""The scripted expert in the real LIBERO simulator: it succeeds, it is blind, its demos train a policy.

Costs (loaded 2-core CPU): an environment 5-10 s, a reset 3-12 s, a blind step 20-50 ms; the
recording test records one raw demo, renders it at 64 px by replaying it, and trains on it (a few minutes).
"""

import json
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

pytest.importorskip("libero.libero")

from libero_eval.env import EpisodeSpec, TaskEnv, run_episode  # noqa: E402
from libero_eval.scripted import ScriptedPolicy  # noqa: E402
from libero_eval.suites import select_tasks  # noqa: E402
from vla_lie_head.data.transforms import flip_upright  # noqa: E402, F401  (torchvision before any GL context)

pytestmark = pytest.mark.sim
ROOT = Path(__file__).resolve().parents[2]
SUITE, TASK = "libero_object", 0  # pick up the alphabet soup and place it in the basket


def drive(gen, policy):
    requests = []
    try:
        req = next(gen)
        while True:
            requests.append(req)
            req = gen.send(policy.predict_action_chunk({"instruction": [req.instruction],
                                                        "privileged": [req.privileged]})[0])
    except StopIteration as stop:
        return requests, stop.value


def test_a_scripted_episode_succeeds_without_rendering_a_frame():
    env = TaskEnv(select_tasks(SUITE, [TASK])[0])
    try:
        policy = ScriptedPolicy()
        requests, out = drive(run_episode(env, EpisodeSpec(0, SUITE, TASK, 0, 280), privileged=True, cameras=False),
                              policy)
    finally:
        env.close()
    assert out.success and 50 < out.steps < 280
    assert out.goals == {"in alphabet_soup_1 basket_1_contain_region": True}   # LIBERO's predicate, as success
    phases = policy.phases((0, SUITE, TASK, 0))
    assert phases[:4] == ["descend", "close", "lift", "transport"]
    state = requests[-1].privileged
    assert state["episode"] == (0, SUITE, TASK, 0) and state["task_name"].startswith("pick_up_the_alphabet_soup")
    # ground truth at the end: the can is over the basket's region, and the eef is where robosuite says
    can, region = state["objects"]["alphabet_soup_1"], state["sites"]["basket_1_contain_region"]
    assert np.all(np.abs(can["pos"][:2] - region["pos"][:2]) < region["size"][:2])
    # (robosuite samples its observables inside the physics sub-steps; MuJoCo's state is read after the last one)
    np.testing.assert_allclose(state["eef"]["pos"], requests[-1].proprio[:3], atol=1e-3)
    # blind: after the reset no camera was rendered, every request carries the same stale frames
    for r in requests[1:]:
        np.testing.assert_array_equal(r.images, requests[0].images)


def test_cli_refuses_a_task_without_a_plan_and_keeps_the_records(tmp_path):
    out = tmp_path / "eval"
    out.mkdir()
    # another policy's record (one of the scripted policy's own, without today's identity fields, would be
    # refused first as a record of an older harness: libero_eval/identity.py)
    line = json.dumps({"policy_id": "zero", "eval_seed": 0, "suite": SUITE, "task_id": 0, "trial": 0,
                       "success": True, "error": None, "steps": 130}) + "\n"
    (out / "episodes.jsonl").write_text(line)
    r = subprocess.run([sys.executable, str(ROOT / "scripts/eval_libero.py"), "--policy", "scripted", "--suite", SUITE,
                        "--tasks", "0", "1", "--trials-per-task", "1", "--out", str(out), "--no-progress"],
                       capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert r.returncode == 2
    assert "no plan for task 'pick_up_the_cream_cheese_and_place_it_in_the_basket'" in r.stderr and "it knows" in r.stderr
    assert (out / "episodes.jsonl").read_text() == line


@pytest.mark.slow
def test_scripted_demos_regenerate_and_train_a_policy(tmp_path):
    from libero_eval.scripted.record import RecordConfig, record_demos
    from vla_lie_head.data.dataset import LiberoDataConfig, build_datasets

    raw, regen = tmp_path / "raw", tmp_path / "regen"
    cfg = RecordConfig(SUITE, (TASK,), str(raw), demos_per_task=1, max_attempts=3)
    rep = record_demos(cfg)
    assert rep["files"][0]["kept"] == 1 and rep["short"] == []
    src = Path(rep["files"][0]["output"])
    with h5py.File(src, "r") as f:  # the raw layout: simulator states and actions, no frames (the regenerator renders)
        d = f["data/demo_0"]
        assert "agentview_rgb" not in d["obs"] and "eye_in_hand_rgb" not in d["obs"] and "ee_states" in d["obs"]
        assert d["actions"].shape[1] == 7 and d["states"].shape[0] == d["actions"].shape[0]
        assert json.loads(f["data"].attrs["problem_info"])["language_instruction"].startswith("pick up the alphabet")
        assert set(np.unique(d["actions"][:, -1])) <= {-1.0, 1.0}
    before = src.read_bytes()
    other = RecordConfig(SUITE, (TASK,), str(raw), demos_per_task=1, max_attempts=3, record_seed=1)
    with pytest.raises(FileExistsError, match="not overwriting"):  # other settings never replace recorded demos
        record_demos(other)
    assert src.read_bytes() == before
    r = subprocess.run([sys.executable, str(ROOT / "scripts/regenerate_libero_dataset.py"), "--suite", SUITE, "--tasks",
                        str(TASK), "--raw-dir", str(raw), "--target-dir", str(regen), "--resolution", "64"],
                       capture_output=True, text=True, cwd=ROOT, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "1/1 demos kept" in r.stdout  # the replay of the recorded actions succeeds again
    train, val, stats = build_datasets(LiberoDataConfig(data_dir=str(regen), image_size=56, val_fraction=0.0))
    assert len(train) > 50 and val is None
    sample = train[0]
    assert sample["actions"].shape[-1] == 7 and "alphabet soup" in sample["instruction"]
    run = tmp_path / "run"
    r = subprocess.run([sys.executable, str(ROOT / "scripts/finetune.py"), "--head", "l1", "--run-dir", str(run),
                        f"data.data_dir={regen}", "optim.max_steps=2", "optim.batch_size=2",
                        "loader.make_demo_if_missing=false", "run.eval_every=2"],
                       capture_output=True, text=True, cwd=ROOT, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    assert (run / "policy" / "model.safetensors").is_file()
    losses = [json.loads(x)["loss"] for x in (run / "metrics.jsonl").read_text().splitlines() if '"loss"' in x]
    assert losses and all(np.isfinite(losses))


def test_a_noisy_recording_replays_to_the_same_states_and_teaches_the_clean_actions(tmp_path):
    """DART in the simulator: the recorded ``actions`` (expert + held noise) replay to a success again, and the
    regenerated file's ``expert_actions`` (what the policy learns) are the expert's own, unperturbed."""
    from libero_eval.scripted.record import RecordConfig, record_demos
    from vla_lie_head.data.dataset import LiberoDataConfig, build_datasets
    from vla_lie_head.data.regenerate import RegenerateConfig, regenerate_suite

    raw = tmp_path / "raw"
    rep = record_demos(RecordConfig(SUITE, (TASK,), str(raw), demos_per_task=1, max_attempts=3,
                                    execution_noise=0.2))
    assert rep["files"][0]["kept"] == 1
    src = Path(rep["files"][0]["output"])
    with h5py.File(src, "r") as f:
        executed, labels = f["data/demo_0/actions"][()], f["data/demo_0/expert_actions"][()]
        assert json.loads(f["data"].attrs["scripted_record"])["execution_noise"] == {"sigma": 0.2, "hold": 8}
    np.testing.assert_array_equal(executed[:, -1], labels[:, -1])
    noise = executed[:, :6] - labels[:, :6]
    free = np.abs(executed[:, :6]) < 1.0  # entries not clipped at the controller's range
    held = 0
    for start in range(0, len(noise), 8):  # one draw per dimension, held over each chunk of 8 steps
        for d in range(6):
            values = noise[start:start + 8, d][free[start:start + 8, d]]
            if len(values) > 1:
                assert np.abs(values).min() > 0 and np.allclose(values, values[0], atol=1e-6)
                held += 1
    assert held > len(noise) // 8
    summary = regenerate_suite(SUITE, raw, tmp_path / "regen", RegenerateConfig(cameras=False), task_ids=[TASK])
    assert summary["kept"] == 1  # the perturbed run replays to a success again
    cfg = dict(data_dir=str(tmp_path / "regen"), val_fraction=0.0, observation="state", chunk_size=8)
    taught, _, _ = build_datasets(LiberoDataConfig(**cfg, action_key="expert_actions", stats_dir=str(tmp_path / "s1")))
    plain, _, _ = build_datasets(LiberoDataConfig(**cfg, stats_dir=str(tmp_path / "s2")))
    from vla_lie_head.data.noops import keep_mask

    np.testing.assert_allclose(taught.records[0].actions, labels[keep_mask(executed)], atol=1e-6)
    assert not np.allclose(taught.records[0].actions, plain.records[0].actions)


def test_a_takeover_attempt_is_driven_by_the_policy_then_finished_by_the_expert_that_labels_it():
    """DAgger in the simulator: a committed policy drives the first chunks, the expert labels every state and
    finishes the task from there; after the takeover the executed actions are the labels; a pure function."""
    from libero_eval.scripted.rollout import record_attempt
    from libero_eval.scripted.takeover import Takeover

    task = select_tasks("libero_10", [0])[0]
    takeover = Takeover((str(ROOT / "results/libero_closed_loop_v4/policies/t0-l1-seed0"),), max_prefix_chunks=2)
    env = TaskEnv(task)
    try:
        first = record_attempt(env, 0, 3, 520, None, takeover)
        again = record_attempt(env, 0, 3, 520, None, takeover)
    finally:
        env.close()
    prefix = first.choices["takeover_prefix"]
    assert prefix == takeover.prefix_steps(0, "libero_10", 0, 3) and prefix in (8, 16)
    assert first.success, first.summary()
    executed, labels = first.arrays.actions, first.arrays.expert_actions
    assert labels.shape == executed.shape
    np.testing.assert_array_equal(executed[prefix:], labels[prefix:])  # the expert's own actions after it
    assert np.abs(executed[:prefix, :6] - labels[:prefix, :6]).max() > 1e-3  # before it, the policy's
    np.testing.assert_array_equal(again.arrays.actions, executed)
    np.testing.assert_array_equal(again.arrays.expert_actions, labels)
