"""Policy takeover (DAgger): which expert labels a learner's prefix, how long the prefix is, what it depends on."""

import shutil

import numpy as np
import pytest

from libero_eval.scripted.attempt_store import AttemptStore
from libero_eval.scripted.choices import Choices
from libero_eval.scripted.plans import plan_for
from libero_eval.scripted.record import RecordConfig, attempt_identity
from libero_eval.scripted.rollout import Attempt
from libero_eval.scripted.takeover import ModeTracker, Takeover, all_choices
from libero_eval.suites import TaskInfo
from vla_lie_head.data.writer import DemoArrays

TASK0 = "LIVING_ROOM_SCENE2_put_both_the_alphabet_soup_and_the_tomato_sauce_in_the_basket"
POLICY = "results/libero_closed_loop_v4/policies/t0-l1-seed0"


def test_every_combination_of_choices_is_a_candidate_once():
    plan = plan_for(TASK0)  # two cans: 2 orders x 3 yaws x 3 yaws
    combos = all_choices(plan)
    assert len(combos) == 18 and len(set(combos)) == 18
    default = Choices((1, 0), (90, 180))
    tracker = ModeTracker(plan, default)
    assert tracker.candidates[0] == default and sorted(tracker.candidates, key=str) == sorted(combos, key=str)


class _Constant:
    """An expert that always answers one action (the tracker only reads its chunks)."""

    def __init__(self, action):
        self.action = np.asarray(action, dtype=np.float32)

    def predict_action_chunk(self, batch):
        return self.action[None, None]


def _tracker(actions):
    plan = plan_for(TASK0)
    tracker = ModeTracker(plan, all_choices(plan)[0])
    tracker.experts = [_Constant(actions[i % len(actions)]) for i in range(len(tracker.candidates))]
    return tracker


def test_the_expert_nearest_to_what_the_learner_executed_labels_the_attempt_and_takes_over():
    far, near = [0.5] * 6 + [1.0], [0.1] * 6 + [1.0]
    tracker = _tracker([far, near])  # candidate 1 answers `near`
    executed = np.array([0.12] * 6 + [1.0])
    for _ in range(3):
        assert np.allclose(tracker.step({}, "x")[:6], 0.5)  # before the commit: the default's label
        tracker.executed(executed)
    assert tracker.commit() == tracker.candidates[1]
    assert np.allclose(tracker.step({}, "x")[:6], 0.1)  # after it, the chosen one's
    labels = tracker.chosen_labels()
    assert labels.shape == (4, 7) and np.allclose(labels[:, :6], 0.1)  # its labels for the whole attempt


def test_a_tie_keeps_the_drawn_choices():
    tracker = _tracker([[0.2] * 6 + [1.0]])
    tracker.step({}, "x")
    tracker.executed(np.zeros(7))
    assert tracker.commit() == tracker.candidates[0]


def test_the_prefix_is_whole_chunks_drawn_per_attempt_and_the_drivers_take_turns():
    tk = Takeover((POLICY, POLICY + "/../t0-lie-seed0"), max_prefix_chunks=5)
    prefixes = [tk.prefix_steps(0, "libero_10", 0, k) for k in range(200)]
    assert all(p % 8 == 0 and 8 <= p <= 40 for p in prefixes) and set(prefixes) == {8, 16, 24, 32, 40}
    assert prefixes == [tk.prefix_steps(0, "libero_10", 0, k) for k in range(200)]  # a pure function
    assert prefixes != [tk.prefix_steps(1, "libero_10", 0, k) for k in range(200)]  # ... of the record seed too
    assert [tk.driver(k) for k in range(3)] == [tk.drivers[0], tk.drivers[1], tk.drivers[0]]
    assert not Takeover().active


def test_bad_takeover_settings_are_refused_by_name(tmp_path):
    with pytest.raises(FileNotFoundError, match=f"takeover driver {tmp_path}: not a policy directory"):
        Takeover((str(tmp_path),))
    with pytest.raises(ValueError, match="max_prefix_chunks"):
        Takeover((POLICY,), max_prefix_chunks=0)
    with pytest.raises(FileNotFoundError, match="takeover driver"):
        RecordConfig("libero_10", (0,), str(tmp_path), takeover_drivers=(str(tmp_path / "none"),))


def test_a_takeover_recording_is_identified_by_its_drivers_weights(tmp_path):
    task = TaskInfo(suite="libero_10", task_id=0, name=TASK0, language="t", bddl_file="b.bddl", num_init_states=50)
    plain = attempt_identity(task, RecordConfig("libero_10", (0,), str(tmp_path)))
    assert "takeover" not in plain
    copy = tmp_path / "driver"
    shutil.copytree(POLICY, copy)
    cfg = RecordConfig("libero_10", (0,), str(tmp_path), takeover_drivers=(str(copy),), takeover_max_chunks=7)
    ident = attempt_identity(task, cfg)
    assert ident["takeover"]["max_prefix_chunks"] == 7 and ident["takeover"]["drivers"][0]["path"] == str(copy)
    with open(copy / "model.safetensors", "ab") as f:  # other weights under the same path: another recording
        f.write(b"\0")
    assert attempt_identity(task, cfg)["takeover"] != ident["takeover"]


def test_a_resumed_recording_keeps_the_expert_labels(tmp_path):
    rng = np.random.default_rng(0)
    arrays = DemoArrays(actions=rng.normal(size=(5, 7)), agentview_rgb=None, eye_in_hand_rgb=None,
                        ee_states=rng.normal(size=(5, 6)), gripper_states=rng.normal(size=(5, 2)),
                        joint_states=rng.normal(size=(5, 7)), states=rng.normal(size=(5, 12)),
                        robot_states=rng.normal(size=(5, 9)), model_file="<xml/>",
                        expert_actions=rng.normal(size=(5, 7)))
    store = AttemptStore(tmp_path / "store", {"x": 1})
    store.open()
    store.save(Attempt(0, 11, True, 5, {"order": ["a"], "yaw_deg": [0]}, 1.0, arrays))
    back = AttemptStore(tmp_path / "store", {"x": 1}).open()[0].arrays
    np.testing.assert_array_equal(back.expert_actions, arrays.expert_actions)
    np.testing.assert_array_equal(back.actions, arrays.actions)
