"""The scripted recorder without the simulator: the drawn choices, the attempt schedule, the resumable store."""

import json
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor

import h5py
import numpy as np
import pytest

from libero_eval.scripted import PLANS, canonical, draw
from libero_eval.scripted.attempt_store import AttemptStore
from libero_eval.scripted.choices import YAW_MODES, Choices
from libero_eval.scripted.record import RecordConfig, collect_attempts, mode_counts, record_task
from libero_eval.scripted.rollout import Attempt, placement_seed
from libero_eval.suites import TaskInfo
from vla_lie_head.data.writer import DemoArrays

CAN_AND_BOX = "LIVING_ROOM_SCENE1_put_both_the_alphabet_soup_and_the_cream_cheese_box_in_the_basket"


def test_choices_are_a_pure_function_of_seed_task_and_index_and_cover_the_modes_at_their_weights():
    plan = PLANS[CAN_AND_BOX]
    assert [p.shape for p in plan] == ["can", "box"]
    draws = [draw(plan, 7, CAN_AND_BOX, k) for k in range(3000)]
    assert draws[:50] == [draw(plan, 7, CAN_AND_BOX, k) for k in range(50)]  # recomputed: the same
    assert draws[:50] != [draw(plan, 8, CAN_AND_BOX, k) for k in range(50)]  # another record seed: others
    first = np.mean([d.order[0] == 0 for d in draws])
    assert abs(first - 0.5) < 0.03  # Bernoulli 0.5: which object first
    for step, shape in enumerate(("can", "box")):
        yaws = [d.yaw_deg[d.order.index(step)] for d in draws]
        for yaw, weight in YAW_MODES[shape]:
            assert abs(np.mean([y == yaw for y in yaws]) - weight) < 0.03, (shape, yaw)
        assert set(yaws) == {y for y, _ in YAW_MODES[shape]}
    assert canonical(plan) == Choices((0, 1), (0, 0))


def test_choices_reorder_and_turn_the_plan_and_are_stored_as_json():
    plan = PLANS[CAN_AND_BOX]
    done = Choices((1, 0), (180, 90)).apply(plan)
    assert [p.obj for p in done] == ["cream_cheese_1", "alphabet_soup_1"]
    assert [p.yaw for p in done] == [pytest.approx(np.pi), pytest.approx(np.pi / 2)]
    assert json.loads(Choices((1, 0), (180, 90)).to_json(plan)) == {"order": ["cream_cheese_1", "alphabet_soup_1"],
                                                                  "yaw_deg": [180, 90]}
    with pytest.raises(ValueError, match="do not fit a plan of 2 steps"):
        Choices((0,), (0,)).apply(plan)


def _attempt(k: int, success: bool | None = None) -> Attempt:
    ok = (k * 7919) % 3 != 0 if success is None else success  # attempts 0, 3, 6, ... fail
    arrays = None
    if ok:
        arrays = DemoArrays(actions=np.full((3, 7), float(k)), agentview_rgb=None, eye_in_hand_rgb=None,
                            ee_states=np.zeros((3, 6)), gripper_states=np.zeros((3, 2)), joint_states=np.zeros((3, 7)),
                            states=np.full((3, 5), float(k)), robot_states=np.zeros((3, 9)), model_file="<mujoco/>")
    return Attempt(k, placement_seed(0, "libero_10", 7, k), ok, 3, {"order": ["a", "b"][:: 1 if k % 2 else -1],
                                                                     "yaw_deg": [0, 180]}, 0.01, arrays)


def _threaded_submit(pool: ThreadPoolExecutor, submitted: list[int], fail_at: int | None = None):
    lock = threading.Lock()

    def run(k: int) -> Attempt:
        time.sleep(0.001 * ((k * 37) % 5))  # finish out of order
        if k == fail_at:
            raise RuntimeError(f"worker lost at attempt {k}")
        return _attempt(k)

    def submit(k: int) -> Future:
        with lock:
            submitted.append(k)
        return pool.submit(run, k)
    return submit


@pytest.mark.parametrize("workers", [1, 2, 3])
def test_the_kept_attempts_are_the_first_successes_in_attempt_order_whatever_the_workers(workers):
    with ThreadPoolExecutor(workers) as pool:
        submitted: list[int] = []
        counted = collect_attempts(_threaded_submit(pool, submitted), {}, want=5, cap=30, workers=workers,
                                   on_result=lambda a: None)
    # successes: 1, 2, 4, 5, 7 -> attempts 0..7 are counted, whatever ran past them in parallel
    assert [a.index for a in counted] == list(range(8))
    assert [a.index for a in counted if a.success] == [1, 2, 4, 5, 7]
    assert max(submitted) <= 7 + workers - 1 and len(set(submitted)) == len(submitted)


def test_the_attempt_cap_stops_a_task_and_finished_attempts_are_not_rerun():
    with ThreadPoolExecutor(2) as pool:
        submitted: list[int] = []
        counted = collect_attempts(_threaded_submit(pool, submitted), {}, want=50, cap=6, workers=2,
                                   on_result=lambda a: None)
        assert [a.index for a in counted] == list(range(6)) and sorted(submitted) == list(range(6))
        submitted.clear()
        finished = {k: _attempt(k) for k in (0, 1, 4)}
        counted = collect_attempts(_threaded_submit(pool, submitted), finished, want=3, cap=30, workers=2,
                                   on_result=lambda a: None)
    assert {2, 3} <= set(submitted) <= {2, 3, 5} and [a.index for a in counted] == [0, 1, 2, 3, 4]
    assert mode_counts([a for a in counted if a.success]) == {"first": {"a": 1, "b": 2},
                                                              "yaw_deg": {"a": {"0": 1, "180": 2}, "b": {"0": 2, "180": 1}}}


def test_the_store_keeps_finished_attempts_and_refuses_another_recordings(tmp_path):
    store = AttemptStore(tmp_path / "s", {"record_seed": 0, "task": "t"})
    assert store.open() == {}
    store.save(_attempt(1))
    store.save(_attempt(3))
    again = AttemptStore(tmp_path / "s", {"record_seed": 0, "task": "t"}).open()
    assert sorted(again) == [1, 3] and again[3].success is False and again[3].arrays is None
    np.testing.assert_array_equal(again[1].arrays.states, _attempt(1).arrays.states)
    assert again[1].arrays.model_file == "<mujoco/>" and again[1].choices == _attempt(1).choices
    with pytest.raises(ValueError, match="key 'record_seed' is 0, this recording has 1"):
        AttemptStore(tmp_path / "s", {"record_seed": 1, "task": "t"}).open()


class _FakePool:
    """Runs each attempt in a thread from ``_attempt`` (no simulator); optionally loses attempt ``fail_at``."""

    def __init__(self, fail_at: int | None = None):
        self.threads, self.submitted, self.fail_at = ThreadPoolExecutor(2), [], fail_at

    def submit(self, _fn, _task_d, _seed, k, _max_steps, _noise, _takeover) -> Future:
        return _threaded_submit(self.threads, self.submitted, self.fail_at)(k)


def test_a_crashed_recording_resumes_and_its_file_holds_the_first_successes(tmp_path):
    bddl = tmp_path / "task.bddl"
    bddl.write_text("(define (problem p))")
    task = TaskInfo("libero_10", 7, CAN_AND_BOX, "put both", str(bddl), 50)
    cfg = RecordConfig("libero_10", (7,), str(tmp_path / "raw"), demos_per_task=4, workers=2)
    with pytest.raises(RuntimeError, match="worker lost at attempt 4"):
        record_task(task, cfg, _FakePool(fail_at=4))
    store_dir = tmp_path / "raw" / f"{CAN_AND_BOX}_demo.hdf5.attempts"
    saved = sorted(p.name for p in store_dir.glob("attempt_*.json"))
    assert {"attempt_00000.json", "attempt_00001.json", "attempt_00002.json", "attempt_00003.json"} <= set(saved)
    pool = _FakePool()
    report = record_task(task, cfg, pool)
    assert not set(pool.submitted) & {0, 1, 2, 3} and 4 in pool.submitted  # the finished ones were not rerun
    assert report["kept"] == 4 and report["attempts"] == 6 and report["success_rate"] == pytest.approx(4 / 6)
    assert not store_dir.exists()
    out = tmp_path / "raw" / f"{CAN_AND_BOX}_demo.hdf5"
    with h5py.File(out) as f:
        data = f["data"]
        assert list(data) == ["demo_0", "demo_1", "demo_2", "demo_3"] and data.attrs["num_demos"] == 4
        assert [int(data[k].attrs["scripted_attempt"]) for k in data] == [1, 2, 4, 5]
        assert [float(data[k]["actions"][0, 0]) for k in data] == [1.0, 2.0, 4.0, 5.0]
        assert json.loads(data["demo_0"].attrs["scripted_choices"]) == _attempt(1).choices
        assert "obs/agentview_rgb" not in data["demo_0"]
        assert json.loads(data.attrs["scripted_record"])["demos_per_task"] == 4
    before = out.read_bytes()
    assert record_task(task, cfg, _FakePool())["resumed"] == "complete" and out.read_bytes() == before
    with pytest.raises(FileExistsError, match="other settings"):
        record_task(task, RecordConfig("libero_10", (7,), str(tmp_path / "raw"), demos_per_task=5), _FakePool())
    assert out.read_bytes() == before
