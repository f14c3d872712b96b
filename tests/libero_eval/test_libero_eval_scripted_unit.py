"""The scripted expert without the simulator: the controller convention, plans, refusals."""

import numpy as np
import pytest

from libero_eval.scripted import PLANS, ScriptedPolicy, plan_for
from libero_eval.scripted.motion import (
    POS_SCALE,
    ROT_SCALE,
    TOP_DOWN,
    eef_yaw,
    quat_xyzw_to_mat,
    rotation_log,
    servo_action,
    wrist_yaw_error,
    yaw_rotation,
)
from libero_eval.scripted.pick_place import PhaseState, PickPlace, canonical_yaw, pick_place_step


def _rodrigues(w):
    """float64 reference exp map."""
    th = np.linalg.norm(w)
    if th == 0:
        return np.eye(3)
    k = w / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K


@pytest.mark.parametrize("angle", [0.0, 1e-8, 1e-4, 0.3, 2.0, np.pi - 1e-2, np.pi - 1e-5, np.pi])
def test_rotation_log_inverts_the_exp_map_near_zero_and_pi(angle):
    rng = np.random.default_rng(3)
    for _ in range(5):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        w = angle * axis
        got = rotation_log(_rodrigues(w))
        if angle > np.pi - 1e-3:  # at pi, w and -w are the same rotation
            assert np.allclose(_rodrigues(got), _rodrigues(w), atol=1e-6)
            assert np.linalg.norm(got) == pytest.approx(angle, abs=1e-6)
        else:
            assert np.allclose(got, w, atol=1e-9 + 1e-7 * angle)


def test_quaternion_matrix_matches_the_exp_map():
    w = np.array([0.3, -0.2, 0.9])
    th = np.linalg.norm(w)
    q = np.concatenate([np.sin(th / 2) * w / th, [np.cos(th / 2)]])  # x, y, z, w
    assert np.allclose(quat_xyzw_to_mat(q), _rodrigues(w), atol=1e-12)


def test_servo_action_is_in_the_controller_units_and_saturates():
    q_down = np.array([1.0, 0.0, 0.0, 0.0])  # pi about x: TOP_DOWN
    a = servo_action(np.zeros(3), q_down, np.array([0.01, 0.0, -0.02]), TOP_DOWN, 1.0)
    assert a.dtype == np.float32 and a.shape == (7,)
    assert np.allclose(a[:3], [0.01 / POS_SCALE, 0.0, -0.02 / POS_SCALE], atol=1e-6) and np.allclose(a[3:6], 0, atol=1e-6)
    assert a[6] == 1.0
    far = servo_action(np.zeros(3), q_down, np.array([1.0, 1.0, 0.0]), TOP_DOWN, -1.0, max_speed=0.5)
    assert np.linalg.norm(far[:3]) == pytest.approx(0.5, abs=1e-6) and far[0] == pytest.approx(far[1])
    # a small world-frame yaw error: the rotation part is R_target R^T (left-multiplied), in 0.5 rad units
    yaw = 0.1
    target = _rodrigues(np.array([0, 0, yaw])) @ TOP_DOWN
    r = servo_action(np.zeros(3), q_down, np.zeros(3), target, -1.0)
    assert np.allclose(r[3:6], [0, 0, yaw / ROT_SCALE], atol=1e-6)


def test_unknown_task_is_refused_with_the_known_ones():
    with pytest.raises(ValueError, match="no plan for task 'open_the_top_drawer'.*it knows"):
        plan_for("open_the_top_drawer")
    ScriptedPolicy().check_tasks(list(PLANS))
    with pytest.raises(ValueError, match="no plan"):
        ScriptedPolicy().check_tasks([next(iter(PLANS)), "put_the_bowl_on_the_plate"])


def test_policy_without_privileged_state_says_so():
    with pytest.raises(ValueError, match="no 'privileged' state"):
        ScriptedPolicy().predict_action_chunk({"instruction": ["x"], "images": np.zeros((1, 2, 8, 8, 3))})
    with pytest.raises(ValueError, match="chunk_len"):
        ScriptedPolicy(chunk_len=0)


def _state(eef, obj_lo, obj_hi, quat=(1.0, 0, 0, 0), q7=2.356):
    """A scene of one object and one bin; the eef top-down (yaw 0 at q7 = 2.356, as the Panda in LIBERO)."""
    return {"eef": {"pos": np.asarray(eef, float), "quat": np.asarray(quat, float)},
            "arm": {"qpos": np.array([0, 0, 0, -2.3, 0, 2.2, q7]), "lo": np.full(7, -2.8973), "hi": np.full(7, 2.8973)},
            "objects": {"can": {"aabb_lo": np.asarray(obj_lo, float), "aabb_hi": np.asarray(obj_hi, float)},
                        "bin": {"aabb_lo": np.array([0.3, 0.3, 0.0]), "aabb_hi": np.array([0.5, 0.5, 0.1])}},
            "sites": {"bin_region": {"pos": np.array([0.4, 0.4, 0.05]), "size": np.array([0.05, 0.05, 0.05])}}}


def test_pick_place_phases_follow_the_ground_truth():
    task, ps = PickPlace("can", "bin", "bin_region"), PhaseState()
    lo, hi = [-0.03, -0.03, 0.0], [0.03, 0.03, 0.1]
    a, _ = pick_place_step(task, ps, _state([0.2, 0.0, 0.3], lo, hi))  # far: move over the can, gripper open
    assert ps.phase == "approach" and a[0] < 0 and a[6] == -1.0
    pick_place_step(task, ps, _state([0.0, 0.0, 0.2], lo, hi))  # above it at hover height: descend
    assert ps.phase == "descend" and ps.grasp_z == pytest.approx(0.1 - 0.035)
    pick_place_step(task, ps, _state([0.0, 0.0, 0.065], lo, hi))
    assert ps.phase == "close"
    for _ in range(12):
        a, _ = pick_place_step(task, ps, _state([0.0, 0.0, 0.065], lo, hi))
    assert ps.phase == "lift" and a[6] == 1.0
    # the eef rose but the can stayed on the table: a failed grasp goes back to the approach
    pick_place_step(task, ps, _state([0.0, 0.0, 0.2], lo, hi))
    assert ps.phase == "approach" and ps.retries == 1
    with pytest.raises(KeyError, match="object 'cup' is not in this scene"):
        pick_place_step(PickPlace("cup", "bin", "bin_region"), PhaseState(), _state([0, 0, 0.3], lo, hi))


def _quat_of_yaw(yaw):
    """x, y, z, w of ``yaw_rotation(yaw)`` (a half turn about the horizontal axis at yaw / 2)."""
    return np.array([np.cos(yaw / 2), np.sin(yaw / 2), 0.0, 0.0])


def test_eef_yaw_is_the_fingers_axis_and_inverts_yaw_rotation():
    for yaw in (0.0, 0.7, np.pi / 2, -2.0, 3.0):
        q = _quat_of_yaw(yaw)
        assert np.allclose(quat_xyzw_to_mat(q), yaw_rotation(yaw), atol=1e-12)
        assert eef_yaw(q) == pytest.approx(yaw, abs=1e-9)
    assert np.allclose(yaw_rotation(0.0), TOP_DOWN)


def test_wrist_turn_goes_the_long_way_round_when_the_short_one_meets_joint_7s_limit():
    lo, hi = -2.8973, 2.8973
    # from yaw pi/2 (q7 = 0.785) to yaw -pi/2: a half turn either way; only +pi keeps q7 inside (-2.36, not 3.93)
    assert wrist_yaw_error(-np.pi / 2, np.pi / 2, 0.785, lo, hi) == pytest.approx(np.pi)
    # a small turn the short way: taken
    assert wrist_yaw_error(0.2, 0.0, 0.0, lo, hi) == pytest.approx(0.2)
    # yaw 0 -> 2.5 the short way (+2.5) would take q7 from -1.2 to -3.7, past the limit: the long way (-3.78,
    # q7 to 2.58)
    assert wrist_yaw_error(2.5, 0.0, -1.2, lo, hi) == pytest.approx(2.5 - 2 * np.pi)
    # a quarter turn from q7 = -2.8: the long way (q7 to 1.91); from q7 = -1.5 neither way fits (q7 to -3.07 or
    # 3.21): the short one (the arm stops at the limit)
    assert wrist_yaw_error(np.pi / 2, 0.0, -2.8, lo, hi) == pytest.approx(np.pi / 2 - 2 * np.pi)
    assert wrist_yaw_error(np.pi / 2, 0.0, -1.5, lo, hi) == pytest.approx(np.pi / 2)


def test_a_box_is_grasped_across_its_short_side_and_the_yaw_stays_on_its_branch():
    task = PickPlace("box", "bin", "bin_region", shape="box")
    half = np.array([0.04, 0.02, 0.009])  # long along body x, short along body y
    for turn in (0.0, 0.3, np.pi / 2):
        rot = _rodrigues(np.array([0.0, 0.0, turn]))
        obj = {"box_rot": rot, "box_half": half}
        yaw = canonical_yaw(task, obj, None)
        fingers = np.array([np.cos(yaw), np.sin(yaw)])
        assert abs(fingers @ rot[:2, 1]) == pytest.approx(1.0, abs=1e-9)  # along the short (body y) axis
        assert 0.0 <= yaw < np.pi
        # once chosen, the equivalent yaw nearest the previous one is kept (no half-turn flips near the wrap)
        assert canonical_yaw(task, obj, yaw + np.pi + 0.01) == pytest.approx(yaw + np.pi)
    # a box standing on its end: the two horizontal axes are body x and z
    upright = {"box_rot": _rodrigues(np.array([np.pi / 2, 0.0, 0.0])), "box_half": np.array([0.01, 0.05, 0.03])}
    yaw = canonical_yaw(task, upright, None)
    assert abs(np.cos(yaw)) == pytest.approx(1.0, abs=1e-9)  # body x (half 0.01) lies along world x
    assert canonical_yaw(PickPlace("can", "bin", "bin_region"), {}, None) == 0.0
    with pytest.raises(ValueError, match="shape"):
        PickPlace("x", "bin", "bin_region", shape="sphere")


def test_the_wrist_turns_to_the_grasp_yaw_before_the_descent():
    task, ps = PickPlace("can", "bin", "bin_region", yaw=np.pi / 2), PhaseState()
    lo, hi = [-0.03, -0.03, 0.0], [0.03, 0.03, 0.1]
    # over the can at hover height, but the fingers still at yaw 0: stay in the approach, turn toward +pi/2
    a, _ = pick_place_step(task, ps, _state([0.0, 0.0, 0.2], lo, hi))
    assert ps.phase == "approach" and ps.grasp_yaw == pytest.approx(np.pi / 2)
    assert a[5] == pytest.approx(0.4 / ROT_SCALE, abs=1e-3) and np.allclose(a[3:5], 0, atol=1e-6)
    pick_place_step(task, ps, _state([0.0, 0.0, 0.2], lo, hi, quat=_quat_of_yaw(np.pi / 2), q7=0.785))
    assert ps.phase == "descend"
