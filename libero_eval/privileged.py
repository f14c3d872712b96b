"""Privileged simulator state for policies that declare they need it (the scripted expert).

A learned policy sees only cameras and proprio; a reference policy that must *succeed* needs the
ground truth: every object's and fixture's pose, its collision extent, the BDDL regions (sites) and
the articulated joints' positions. It is read from MuJoCo inside the worker (where the simulator
lives) and travels with the observation as plain numpy arrays, so nothing else about the episode
changes for the policy that receives it.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def _body_subtree(model: Any, root: int) -> list[int]:
    """The body ``root`` and every body below it (an object's geoms hang on child bodies too)."""
    out = []
    for b in range(model.nbody):
        x = b
        while x not in (0, root):
            x = int(model.body_parentid[x])
        if x == root:
            out.append(b)
    return out


def _collision_geoms(model: Any, bodies: list[int]) -> np.ndarray:
    """The geoms of ``bodies`` that collide (visual-only geoms have contype = conaffinity = 0)."""
    geoms = np.flatnonzero(np.isin(model.geom_bodyid, bodies))
    return geoms[(model.geom_contype[geoms] != 0) | (model.geom_conaffinity[geoms] != 0)]


def _body_box(model: Any, data: Any, body: int, geoms: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centre (world) and half extents (body frame) of ``geoms``' box in the body's own frame: a box's
    faces, which a grasp must line up with, are where the world box cannot say (it grows as the box turns)."""
    if len(geoms) == 0:
        return np.full(3, np.nan), np.full(3, np.nan)
    rot_b = data.xmat[body].reshape(3, 3)
    rot = np.einsum("ji,gjk->gik", rot_b, data.geom_xmat[geoms].reshape(-1, 3, 3))  # geom -> body
    center, half = model.geom_aabb[geoms, :3], model.geom_aabb[geoms, 3:]
    mid = (data.geom_xpos[geoms] - data.xpos[body]) @ rot_b + np.einsum("gij,gj->gi", rot, center)
    ext = np.einsum("gij,gj->gi", np.abs(rot), half)
    lo, hi = (mid - ext).min(axis=0), (mid + ext).max(axis=0)
    return data.xpos[body] + rot_b @ ((lo + hi) / 2.0), (hi - lo) / 2.0


def _world_aabb(model: Any, data: Any, geoms: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned world box of ``geoms`` (from each geom's local box, rotated)."""
    if len(geoms) == 0:
        return np.full(3, np.nan), np.full(3, np.nan)
    center, half = model.geom_aabb[geoms, :3], model.geom_aabb[geoms, 3:]
    rot = data.geom_xmat[geoms].reshape(-1, 3, 3)
    ext = np.einsum("gij,gj->gi", np.abs(rot), half)
    mid = data.geom_xpos[geoms] + np.einsum("gij,gj->gi", rot, center)
    return (mid - ext).min(axis=0), (mid + ext).max(axis=0)


class PrivilegedReader:
    """Reads the state of one LIBERO task environment (built once per environment: the body lists)."""

    def __init__(self, libero_env: Any):
        self.env = libero_env
        model = libero_env.sim.model._model
        self.model = model
        self.geoms = {name: _collision_geoms(model, _body_subtree(model, bid))
                      for name, bid in libero_env.obj_body_id.items()}
        self.site_ids = {name: model.site(name).id for name in libero_env.object_sites_dict
                         if _has_site(model, name)}
        robot_prefixes = ("robot0_", "gripper0_", "mount0_")
        self.arm_joints = [j for j in range(model.njnt) if model.joint(j).name.startswith("robot0_joint")]
        self.joints = [model.joint(j).name for j in range(model.njnt)
                       if not model.joint(j).name.startswith(robot_prefixes) and model.jnt_type[j] in (2, 3)]

    def read(self) -> dict[str, Any]:
        """``objects``: name -> pos, quat (x, y, z, w), aabb_lo, aabb_hi; ``sites``: name -> pos, size;
        and ``box_rot`` (3x3 body rotation, world), ``box_centre``, ``box_half`` (the collision geoms' box in the
        body frame); ``joints``: name -> qpos (hinge/slide joints of fixtures); ``eef``: pos, quat;
        ``gripper_qpos``; ``arm``: qpos, lo, hi of the arm's joints (a wrist turn must stay inside its range)."""
        sim = self.env.sim
        data = sim.data._data
        objects = {}
        for name, bid in self.env.obj_body_id.items():
            w, x, y, z = data.xquat[bid]
            lo, hi = _world_aabb(self.model, data, self.geoms[name])
            centre, half = _body_box(self.model, data, bid, self.geoms[name])
            objects[name] = {"pos": data.xpos[bid].copy(), "quat": np.array([x, y, z, w]), "aabb_lo": lo, "aabb_hi": hi,
                             "box_rot": data.xmat[bid].reshape(3, 3).copy(), "box_centre": centre, "box_half": half}
        sites = {name: {"pos": data.site_xpos[sid].copy(), "size": self.model.site_size[sid].copy()}
                 for name, sid in self.site_ids.items()}
        joints = {name: float(data.qpos[self.model.jnt_qposadr[self.model.joint(name).id]]) for name in self.joints}
        robot = self.env.robots[0]
        eef_site = robot.eef_site_id if isinstance(robot.eef_site_id, int) else robot.eef_site_id["right"]
        eef_quat_wxyz = _mat_to_quat_wxyz(data.site_xmat[eef_site].reshape(3, 3))
        return {
            "objects": objects,
            "sites": sites,
            "joints": joints,
            "eef": {"pos": data.site_xpos[eef_site].copy(), "quat": np.roll(eef_quat_wxyz, -1)},
            "gripper_qpos": data.qpos[robot._ref_gripper_joint_pos_indexes].copy(),
            "arm": {"qpos": data.qpos[self.model.jnt_qposadr[self.arm_joints]].copy(),
                    "lo": self.model.jnt_range[self.arm_joints, 0].copy(),
                    "hi": self.model.jnt_range[self.arm_joints, 1].copy()},
        }


def _has_site(model: Any, name: str) -> bool:
    try:
        model.site(name)
    except KeyError:
        return False
    return True


def _mat_to_quat_wxyz(rot: np.ndarray) -> np.ndarray:
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(rot, dtype=np.float64).reshape(9))
    return q
