"""Object poses as a policy input: the one owner of their layout, from stored states and from live ones.

The privileged-state condition (issue 23) conditions a policy on the robot proprio *and* the pose of
every movable object of the scene. At training the poses are read from a demo's stored simulator
``states`` (robosuite's flattened ``[time, qpos, qvel]``) and the model XML stored with the demo; in the
simulator they come from ``libero_eval.privileged`` (MuJoCo's body poses). Both give the same numbers
because a LIBERO object is a top-level body on a free joint: its seven qpos entries *are* its world
position and (w, x, y, z) quaternion (checked against the live simulator by the tests).

Per object, in name order: position (3) and the first two columns of its rotation matrix (6), a
continuous code of the orientation (a quaternion's sign is arbitrary; a matrix is not).
"""

from __future__ import annotations

import functools
import hashlib
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch

from vla_lie_head.contract import OBJECT_POSE_DIM
from vla_lie_head.geometry.quaternion import quaternion_to_matrix

POSE_DIM = OBJECT_POSE_DIM  # position 3 + two rotation-matrix columns 6
_ROBOT_PREFIXES = ("robot0_", "gripper0_", "mount0_")
_ROOT_SUFFIX = "_main"  # robosuite names an object's root body "<object>_main"


def pose_features(pos: np.ndarray, quat_wxyz: np.ndarray) -> np.ndarray:
    """``(..., 3)`` positions and ``(..., 4)`` (w, x, y, z) quaternions -> ``(..., 9)`` float64 features."""
    rot = quaternion_to_matrix(torch.as_tensor(np.asarray(quat_wxyz, dtype=np.float64))).numpy()
    cols = np.concatenate([rot[..., :, 0], rot[..., :, 1]], axis=-1)
    return np.concatenate([np.asarray(pos, dtype=np.float64), cols], axis=-1)


@functools.lru_cache(maxsize=8)
def _compiled(xml_digest: str, xml: str) -> Any:
    import mujoco  # robosuite's simulator; only the privileged-state condition needs it

    return mujoco.MjModel.from_xml_string(xml)


def free_objects(model_xml: str, where: str = "model_file") -> dict[str, int]:
    """Object name -> qpos address of its free joint, for every free-jointed body that is not the robot's.

    ``where`` names the XML's origin in errors (file and demo)."""
    try:
        model = _compiled(hashlib.sha256(model_xml.encode()).hexdigest(), model_xml)
    except Exception as err:  # mujoco's own error type: an XML whose meshes are not on this machine, ...
        raise ValueError(f"{where}: the stored model XML does not compile ({type(err).__name__}: "
                         f"{str(err).splitlines()[0][:200] if str(err) else ''})") from None
    out = {}
    for j in range(model.njnt):
        if int(model.jnt_type[j]) != 0:  # mjJNT_FREE
            continue
        body = model.body(int(model.jnt_bodyid[j])).name
        if body.startswith(_ROBOT_PREFIXES):
            continue
        if int(model.body_parentid[model.jnt_bodyid[j]]) != 0:
            raise ValueError(f"{where}: free-jointed body {body!r} is not a child of the world; its qpos is not "
                             "its world pose")
        out[body[: -len(_ROOT_SUFFIX)] if body.endswith(_ROOT_SUFFIX) else body] = int(model.jnt_qposadr[j])
    return dict(sorted(out.items()))


def poses_from_states(states: np.ndarray, model_xml: str, names: Sequence[str] | None = None,
                      where: str = "states") -> tuple[list[str], np.ndarray]:
    """Stored flattened states ``(T, 1 + nq + nv)`` -> ``(names, (T, 9 K))`` for the named objects (all
    free objects, in name order, when ``names`` is None)."""
    addresses = free_objects(model_xml, where)
    chosen = list(addresses) if names is None else list(names)
    missing = [n for n in chosen if n not in addresses]
    if missing:
        raise ValueError(f"{where}: objects {missing} are not free objects of this scene (it has {list(addresses)})")
    states = np.asarray(states, dtype=np.float64)
    if states.ndim != 2:
        raise ValueError(f"{where}: expected (T, 1 + nq + nv) flattened states, got shape {states.shape}")
    qpos = states[:, 1:]  # robosuite's flatten(): [time, qpos, qvel]
    need = max(addresses[n] for n in chosen) + 7 if chosen else 0
    if qpos.shape[1] < need:
        raise ValueError(f"{where}: {states.shape[1]} columns, too few for the model's qpos (needs > {need})")
    feats = [pose_features(qpos[:, a:a + 3], qpos[:, a + 3:a + 7]) for a in (addresses[n] for n in chosen)]
    return chosen, (np.concatenate(feats, axis=1) if feats else np.zeros((len(states), 0)))


def poses_from_privileged(objects: Mapping[str, Mapping[str, np.ndarray]], names: Sequence[str]) -> np.ndarray:
    """``libero_eval.privileged``'s ``objects`` (pos, quat x y z w) -> ``(9 K,)`` for ``names``."""
    missing = [n for n in names if n not in objects]
    if missing:
        raise KeyError(f"privileged state: objects {missing} are not in this scene (it has {sorted(objects)}); "
                       "the policy was trained on another task")
    rows = []
    for n in names:
        x, y, z, w = np.asarray(objects[n]["quat"], dtype=np.float64)
        rows.append(pose_features(objects[n]["pos"], np.array([w, x, y, z])))
    return np.concatenate(rows) if rows else np.zeros(0)
