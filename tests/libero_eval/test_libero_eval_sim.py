"""On the real LIBERO simulator, with very short episodes (a few steps, one or two tasks).

Costs (2-core CPU): building an environment 5-10 s, a reset 3-12 s, a step 0.15-0.5 s.
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("libero.libero")

from libero_eval.config import EvalJobConfig  # noqa: E402
from libero_eval.evaluate import build_specs, shard_slice  # noqa: E402
from libero_eval.policies import LoadedPolicy, RandomPolicy, ZeroPolicy  # noqa: E402
from libero_eval.protocol import postprocess_actions  # noqa: E402
from libero_eval.results import merge_files, read_records  # noqa: E402
from libero_eval.runner import Job, RunnerOptions, WorkerPool  # noqa: E402
from libero_eval.suites import select_tasks  # noqa: E402
from vla_lie_head.data.transforms import flip_upright  # noqa: E402  (torchvision before any GL context)

pytestmark = pytest.mark.sim
ROOT = Path(__file__).resolve().parents[2]


def jobs_for(tasks, trials, max_steps, seeds=(0,)):
    cfg = EvalJobConfig(suite="libero_10", seeds=list(seeds), trials_per_task=trials, tasks=list(tasks), max_steps=max_steps)
    return [Job(spec, task) for spec, task in build_specs(cfg, select_tasks("libero_10", list(tasks)))]


def lp(policy, pid="test"):
    return LoadedPolicy(policy, pid, pid, None, pid)


def quat2axisangle_ref(q):
    x, y, z, w = (float(v) for v in q)
    den = np.sqrt(1.0 - min(1.0, w * w))
    return np.zeros(3) if den < 1e-12 else np.array([x, y, z]) * 2.0 * np.arccos(np.clip(w, -1, 1)) / den


@pytest.fixture(scope="module")
def env0():
    from libero_eval.env import TaskEnv

    env = TaskEnv(select_tasks("libero_10", [0])[0])
    yield env
    env.close()


def drive(gen, policy):
    """Run an episode generator in-process; returns (observation requests, outcome)."""
    requests = []
    try:
        req = next(gen)
        while True:
            requests.append(req)
            req = gen.send(policy.predict_action_chunk({"instruction": [req.instruction], "noise_seed": [req.noise_seed]})[0])
    except StopIteration as stop:
        return requests, stop.value


def test_skipping_unused_renders_changes_nothing_the_policy_sees(env0):
    from libero_eval.env import EpisodeSpec, run_episode

    spec = EpisodeSpec(0, "libero_10", 0, 0, 17)  # 3 chunks, the last one cut by the step limit
    fast_req, fast = drive(run_episode(env0, spec), RandomPolicy())
    full_req, full = drive(run_episode(env0, spec, render_every_step=True), RandomPolicy())
    assert len(fast_req) == len(full_req) == 3
    for a, b in zip(fast_req, full_req):
        np.testing.assert_array_equal(a.images, b.images)
        np.testing.assert_array_equal(a.proprio, b.proprio)
        assert a.noise_seed == b.noise_seed
    assert (fast.actions_sha, fast.state_sha, fast.steps) == (full.actions_sha, full.state_sha, 17)
    # "put both the alphabet soup and the tomato sauce in the basket": two goal predicates, neither met yet
    assert len(fast.goals) == 2 and not any(fast.goals.values())
    assert all(k.startswith("in ") and k.endswith("basket_1_contain_region") for k in fast.goals)


def test_observation_pipeline_and_gripper_in_the_simulator(env0):
    from libero_eval.protocol import DUMMY_ACTION, observation_to_policy_input

    env = env0
    obs = env.reset_to(0, seed=123)
    for _ in range(3):
        obs, _ = env.step(DUMMY_ACTION)
    inp = observation_to_policy_input(obs)
    assert inp["images"].shape == (2, 256, 256, 3)
    np.testing.assert_array_equal(inp["images"][0], obs["agentview_image"][::-1, ::-1])
    np.testing.assert_array_equal(inp["images"][1], obs["robot0_eye_in_hand_image"][::-1, ::-1])
    # upright exactly as the training pipeline turns the stored (upside-down) frames
    raw = np.stack([obs["agentview_image"], obs["robot0_eye_in_hand_image"]])
    np.testing.assert_array_equal(inp["images"], flip_upright(raw, channels_last=True))
    np.testing.assert_allclose(inp["proprio"][:3], obs["robot0_eef_pos"], atol=1e-6)
    np.testing.assert_allclose(inp["proprio"][3:6], quat2axisangle_ref(obs["robot0_eef_quat"]), atol=1e-5)
    np.testing.assert_allclose(inp["proprio"][6:8], obs["robot0_gripper_qpos"], atol=1e-6)
    assert abs(inp["proprio"][3]) > 3.0  # the home pose is near a half turn about x (w near 0)
    # gripper: a continuous +0.3 from the policy closes, -0.2 opens again
    open_width = obs["robot0_gripper_qpos"][0] - obs["robot0_gripper_qpos"][1]
    close = postprocess_actions(np.array([[0, 0, 0, 0, 0, 0, 0.3]]))[0]
    for _ in range(10):
        obs, _ = env.step(close)
    closed_width = obs["robot0_gripper_qpos"][0] - obs["robot0_gripper_qpos"][1]
    reopen = postprocess_actions(np.array([[0, 0, 0, 0, 0, 0, -0.2]]))[0]
    for _ in range(10):
        obs, _ = env.step(reopen)
    reopened = obs["robot0_gripper_qpos"][0] - obs["robot0_gripper_qpos"][1]
    assert closed_width < open_width - 0.01 and reopened > closed_width + 0.01


def test_every_libero10_task_builds_resets_and_steps(tmp_path):
    records = []
    with WorkerPool(RunnerOptions(workers=2, batch_wait_s=0.3)) as pool:
        stats = pool.run(lp(ZeroPolicy(), "zero"), jobs_for(range(10), 1, 1), records.append, progress=False)
    assert stats.episodes == 10 and stats.crashes == 0
    assert sorted(r["task_id"] for r in records) == list(range(10))
    assert len({r["task_name"] for r in records}) == 10
    assert all(r["error"] is None and r["steps"] == 1 and r["success"] is False for r in records)
    # shards of real records merge back to the whole
    files = []
    for i in range(3):
        f = tmp_path / f"episodes.shard-{i}-of-3.jsonl"
        f.write_text("".join(json.dumps(r) + "\n" for r in shard_slice(records, i, 3)))
        files.append(f)
    report = merge_files(files + [files[0]], tmp_path / "merged.jsonl")
    assert report.merged == 10 and report.duplicates == len(shard_slice(records, 0, 3)) and not report.conflicts


class KillWorkerOnce:
    """Kills the worker on its first request, as a crashing simulator would."""

    def __init__(self, pool):
        self.pool, self.killed = pool, False

    def predict_action_chunk(self, batch):
        if not self.killed:
            self.killed = True
            os.kill(self.pool.pids[0], signal.SIGKILL)
        return ZeroPolicy().predict_action_chunk(batch)


class Boom:
    def predict_action_chunk(self, batch):
        raise RuntimeError("boom")


def test_determinism_crash_and_worker_restart():
    with WorkerPool(RunnerOptions(workers=1)) as pool:
        first, again = [], []
        pool.run(lp(RandomPolicy()), jobs_for([0], 2, 8), first.append, progress=False)
        pool.run(lp(RandomPolicy()), jobs_for([0], 1, 8), again.append, progress=False)  # after trial 1 ran
        a = {r["trial"]: r for r in first}
        assert a[0]["actions_sha"] != a[1]["actions_sha"]
        assert (again[0]["actions_sha"], again[0]["state_sha"]) == (a[0]["actions_sha"], a[0]["state_sha"])
        assert again[0]["env_seed"] == a[0]["env_seed"] and again[0]["steps"] == 8

        crashed = []
        pool.run(lp(Boom(), "boom"), jobs_for([0], 1, 8), crashed.append, progress=False)
        assert crashed[0]["success"] is None and "policy error: RuntimeError: boom" in crashed[0]["error"]

        retried = []
        stats = pool.run(lp(KillWorkerOnce(pool), "kill"), jobs_for([0], 1, 8), retried.append, progress=False)
        assert stats.worker_restarts == 1 and stats.retries == 1
        assert len(retried) == 1 and retried[0]["error"] is None and retried[0]["retries"] == 1
        assert retried[0]["steps"] == 8


def test_resume_after_a_killed_run_loses_nothing_and_repeats_nothing(tmp_path):
    out = tmp_path / "run"
    cmd = [sys.executable, str(ROOT / "scripts" / "eval_libero.py"), "--policy", "zero", "--suite", "libero_10",
           "--tasks", "0", "--trials-per-task", "2", "--max-steps", "8", "--workers", "1", "--out", str(out),
           "--no-progress", "--video-episodes", "0:0"]
    episodes = out / "episodes.jsonl"
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and proc.poll() is None:
            if episodes.exists() and len(read_records(episodes)) >= 1:
                break
            time.sleep(0.5)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    before = read_records(episodes)
    assert len(before) == 1, "the run was not interrupted mid-way"
    with episodes.open("a") as fh:  # what a crash in the middle of a write leaves behind
        fh.write('{"policy_id": "zero", "eval_seed": 0, "suite": "libe')
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=400)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "removed a truncated last line" in done.stderr
    assert f"{2 - len(before)} episodes to run, {len(before)} already recorded" in done.stderr
    after = read_records(episodes)
    assert sorted(r["trial"] for r in after) == [0, 1]  # none lost, none twice
    assert after[: len(before)] == before
    video = out / "videos" / "zero" / "libero_10-task00-seed0-trial00.mp4"
    assert video.stat().st_size > 1000 and after[0]["video"] == str(video)
    assert (out / "summary.md").is_file() and (out / "summary.png").is_file()
