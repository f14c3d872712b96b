"""Cartesian targets -> OSC_POSE actions, in the controller's own convention.

robosuite's ``OSC_POSE`` (as LIBERO configures it) reads ``a[0:3]`` as a world-frame position delta
of 0.05 m per unit and ``a[3:6]`` as an axis-angle rotation of 0.5 rad per unit applied on the left
(``R_goal = exp(w) R``); the goal is re-anchored at the current pose every step. A proportional
step that aims the goal at the target, saturated, is therefore a velocity-limited servo.
"""

from __future__ import annotations

import numpy as np

POS_SCALE = 0.05  # m per action unit (controller output_max)
ROT_SCALE = 0.5  # rad per action unit
OPEN, CLOSE = -1.0, 1.0


def quat_xyzw_to_mat(q: np.ndarray) -> np.ndarray:
    x, y, z, w = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def rotation_log(rot: np.ndarray) -> np.ndarray:
    """Axis-angle vector of a rotation matrix (angle in [0, pi]); stable near 0 and near pi."""
    cos = np.clip((np.trace(rot) - 1.0) / 2.0, -1.0, 1.0)
    angle = float(np.arccos(cos))
    skew = np.array([rot[2, 1] - rot[1, 2], rot[0, 2] - rot[2, 0], rot[1, 0] - rot[0, 1]])
    if angle < 1e-6:
        return 0.5 * skew
    if np.pi - angle < 1e-3:  # sin(angle) is too small to divide by: the axis from the symmetric part,
        # (R + R^T) / 2 = cos(angle) I + (1 - cos(angle)) k k^T exactly
        b = ((rot + rot.T) / 2.0 - cos * np.eye(3)) / (1.0 - cos)
        axis = b[int(np.argmax(np.diag(b)))]
        axis = axis / np.linalg.norm(axis)
        if axis @ skew < 0:
            axis = -axis
        return angle * axis
    return angle / (2.0 * np.sin(angle)) * skew


def servo_action(
    eef_pos: np.ndarray, eef_quat: np.ndarray, target_pos: np.ndarray, target_rot: np.ndarray, gripper: float,
    max_speed: float = 1.0,
) -> np.ndarray:
    """One action that moves the eef toward ``target_pos`` / ``target_rot`` (3x3, world), saturated."""
    dpos = (np.asarray(target_pos) - np.asarray(eef_pos)) / POS_SCALE
    norm = np.linalg.norm(dpos)
    if norm > max_speed:
        dpos = dpos * (max_speed / norm)
    drot = rotation_log(target_rot @ quat_xyzw_to_mat(eef_quat).T) / ROT_SCALE
    drot = np.clip(drot, -1.0, 1.0)
    return np.concatenate([dpos, drot, [gripper]]).astype(np.float32)


# The Panda's top-down grasp: gripper z axis pointing at the floor (a half turn about world x).
TOP_DOWN = np.diag([1.0, -1.0, -1.0])


def yaw_rotation(yaw: float) -> np.ndarray:
    """The top-down grasp turned by ``yaw`` about world z (yaw 0 is ``TOP_DOWN``: fingers along world x)."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ TOP_DOWN


def eef_yaw(eef_quat: np.ndarray) -> float:
    """The world yaw of the fingers' axis (the eef's x axis; the fingers close along it), in (-pi, pi]."""
    x_axis = quat_xyzw_to_mat(eef_quat)[:, 0]
    return float(np.arctan2(x_axis[1], x_axis[0]))


def wrap_angle(a: float) -> float:
    return float((a + np.pi) % (2.0 * np.pi) - np.pi)


# Joint 7 turns the hand about its own axis, which points at the floor in a top-down grasp: +q7 turns the
# fingers' world yaw by -q7 (measured: yaw pi/2 at q7 = 0.785, yaw 0 at q7 = 2.356, jointly with joint 1's turn).
WRIST_YAW_SIGN = -1.0
WRIST_MARGIN = 0.15  # rad kept from joint 7's limits


def wrist_yaw_error(target: float, current: float, q7: float, q7_lo: float, q7_hi: float) -> float:
    """The turn about world z from ``current`` to ``target`` yaw that keeps joint 7 inside its range.

    A yaw is the same orientation every 2 pi, but the wrist's range (+-2.90 rad) is not: the shorter way
    round can run into the limit where the longer one does not, so the way is chosen by where q7 ends up.
    """
    err = wrap_angle(target - current)
    for turn in (err, err - np.copysign(2.0 * np.pi, err)):
        if q7_lo + WRIST_MARGIN <= q7 + WRIST_YAW_SIGN * turn <= q7_hi - WRIST_MARGIN:
            return float(turn)
    return float(err)  # unreachable either way: the shorter turn (it stops at the limit, the grasp is retried)
