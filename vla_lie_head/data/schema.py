"""The LIBERO demonstration-file schema: key names, layout detection, and a validating scan.

One HDF5 file per task (``<TASK_NAME>_demo.hdf5``), demos under ``data/demo_<i>/`` with ``actions (T, 7)``,
``obs/agentview_rgb`` and ``obs/eye_in_hand_rgb`` ``(T, H, W, 3) uint8`` (rendered upside down),
``obs/ee_states (T, 6)`` (eef position + axis-angle), ``obs/gripper_states (T, 2)``, ``obs/joint_states``,
``states``, ``robot_states``, ``rewards``, ``dones``.

Two layouts exist:

* ``released``: LIBERO's files (``scripts/create_dataset.py``), 128 px, no-op actions kept; ``data`` carries
  ``env_args``, ``problem_info`` (JSON with ``language_instruction``), ``bddl_file_name``, ``total``...
  Each row holds the observation recorded *after* ``env.step(a_j)`` next to ``a_j`` (and the first 5 steps
  are dropped), so row ``k``'s observation precedes row ``k + 1``'s action: ``released_pairing="shift"``
  pairs them that way, ``"refuse"`` (the training default) asks for regeneration instead.
* ``regenerated``: OpenVLA-OFT's ``regenerate_libero_dataset.py`` output, 256 px, no-ops removed, failed
  demos dropped, *no* attributes on ``data``, and the observation recorded *before* each action.

The instruction always comes from the file name (the words after the last ``*SCENE*`` token), as LIBERO's
benchmark (``grab_language_from_filename``) and OFT's RLDS builder take it, so training sees the text the
evaluation sends (``task.language``); a ``problem_info`` that says otherwise is logged as a warning (it
differs for 29 of LIBERO's 130 tasks, none of libero_10's,
ignoring case: checked on the installed BDDL files' ``:language``).

The scan reads the small arrays (actions, proprio) of every demo and only the *shapes* of the images.
"""

from __future__ import annotations

import json
import logging
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import h5py
import numpy as np

from vla_lie_head.contract import ACTION_DIM, PROPRIO_LAYOUT

from .writer import EXPERT_ACTIONS_KEY

log = logging.getLogger(__name__)

AGENTVIEW_KEY = "obs/agentview_rgb"
WRIST_KEY = "obs/eye_in_hand_rgb"
IMAGE_KEYS = (AGENTVIEW_KEY, WRIST_KEY)
EE_STATES_KEY = "obs/ee_states"
GRIPPER_STATES_KEY = "obs/gripper_states"
EE_DIM = sum(n for name, n in PROPRIO_LAYOUT if name.startswith("eef_"))  # obs/ee_states: pos + axis-angle
GRIPPER_DIM = dict(PROPRIO_LAYOUT)["gripper_qpos"]  # obs/gripper_states
_ACTION_TOL = 1e-6
_DEMO_RE = re.compile(r"^demo_(\d+)$")
RELEASED_PAIRINGS = ("refuse", "shift", "as_stored")
# Where a demo's training labels are read: ``actions`` (what was executed: every LIBERO file), or
# ``expert_actions`` (a scripted demo recorded with execution noise, DART: the expert's clean action at each
# executed state; libero_eval/scripted/execution_noise.py). Proprio and states are the same either way.
ACTION_KEYS = ("actions", EXPERT_ACTIONS_KEY)


class DataError(ValueError):
    """A demonstration file that does not follow the LIBERO schema (message names file, demo, key)."""


@dataclass
class DemoRecord:
    """One validated demo: its small arrays in memory, images left on disk."""

    file: str
    demo: str
    instruction: str
    layout: str                      # "released" | "regenerated"
    actions: np.ndarray              # (T, 7) float32, raw
    proprio: np.ndarray              # (T, 8) float32: ee_states (6) + gripper_states (2) [+ object poses]
    image_shapes: tuple[tuple[int, int], ...]   # (H, W) of agentview, wrist; () for a file without frames
    objects: tuple[str, ...] = ()    # objects whose poses follow the proprio (object_state.py), in order

    @property
    def length(self) -> int:
        return int(self.actions.shape[0])


def find_hdf5_files(source: str | os.PathLike | Iterable[str | os.PathLike]) -> list[Path]:
    """A directory (its ``*.hdf5`` files, sorted), one file, or a list of files."""
    if isinstance(source, (str, os.PathLike)):
        path = Path(source)
        if path.is_dir():
            files = sorted(p for p in path.glob("*.hdf5") if p.is_file())
            if not files:
                raise FileNotFoundError(f"{path}: directory holds no *.hdf5 demonstration files")
            return files
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no such file or directory")
        return [path]
    files = [Path(p) for p in source]
    if not files:
        raise FileNotFoundError("no demonstration files given (empty list)")
    missing = [str(p) for p in files if not p.is_file()]
    if missing:
        raise FileNotFoundError(f"demonstration file(s) not found: {missing}")
    return files


def instruction_from_filename(path: str | os.PathLike) -> str:
    """``LIVING_ROOM_SCENE2_put_both_..._basket_demo.hdf5`` -> ``"put both ... basket"``."""
    stem = Path(path).name
    for suffix in ("_demo.hdf5", ".hdf5"):
        if stem.endswith(suffix):
            stem = stem[: -len(suffix)]
            break
    words: list[str] = []
    for w in stem.split("_"):
        if "SCENE" in w:
            words = []
            continue
        words.append(w)
    return " ".join(w for w in words if w)


def _attr_str(value) -> str:
    return value.decode() if isinstance(value, bytes) else str(value)


def _problem_info_instruction(path: Path, data: h5py.Group) -> str | None:
    if "problem_info" not in data.attrs:
        return None
    raw = _attr_str(data.attrs["problem_info"])
    try:
        info = json.loads(raw)
    except json.JSONDecodeError as e:
        raise DataError(f"{path}: data.attrs['problem_info'] is not valid JSON ({e})") from e
    if not isinstance(info, dict) or "language_instruction" not in info:
        raise DataError(f"{path}: data.attrs['problem_info'] has no 'language_instruction' key")
    text = info["language_instruction"]
    if isinstance(text, list):   # some LIBERO tools store a list of strings
        text = " ".join(map(str, text))
    return str(text).strip()


def read_instruction(path: Path, data: h5py.Group) -> tuple[str, str]:
    """``(instruction, layout)``: the file name's words (as LIBERO/OFT); ``problem_info`` only if it has none."""
    layout = "released" if "env_args" in data.attrs else "regenerated"
    from_name = instruction_from_filename(path)
    from_info = _problem_info_instruction(path, data)
    if from_name:
        if from_info is not None and from_info.lower() != from_name.lower():  # the prompt is lowercased
            log.warning("%s: problem_info says %r but the file name (what LIBERO's task.language and OFT use) "
                        "says %r; training on the file name's", path, from_info, from_name)
        return from_name, layout
    if from_info:
        log.warning("%s: no instruction in the file name; using problem_info's %r", path, from_info)
        return from_info, layout
    raise DataError(f"{path}: no instruction in the file name (expected <SCENE>_<words>_demo.hdf5) and no "
                    "data.attrs['problem_info']")


def _dataset(path: Path, demo: str, grp: h5py.Group, key: str) -> h5py.Dataset:
    if key not in grp or not isinstance(grp[key], h5py.Dataset):
        raise DataError(f"{path}: data/{demo}/{key}: missing (expected a dataset; "
                        f"demo holds {sorted(grp.keys())})")
    return grp[key]


def _check_array(path: Path, demo: str, key: str, x: np.ndarray, T: int, dim: int) -> np.ndarray:
    if x.ndim != 2 or x.shape != (T, dim):
        raise DataError(f"{path}: data/{demo}/{key}: shape {x.shape}, expected ({T}, {dim})")
    bad = ~np.isfinite(x)
    if bad.any():
        t = int(np.argwhere(bad)[0][0])
        raise DataError(f"{path}: data/{demo}/{key}: non-finite value at timestep {t}")
    return x


def _read_actions(path: Path, demo: str, grp: h5py.Group, key: str, T: int | None = None) -> np.ndarray:
    actions = np.asarray(_dataset(path, demo, grp, key)[()], dtype=np.float64)
    if actions.ndim != 2 or actions.shape[1] != ACTION_DIM or actions.shape[0] == 0 or (
            T is not None and actions.shape[0] != T):
        raise DataError(f"{path}: data/{demo}/{key}: shape {actions.shape}, expected "
                        f"({'T>0' if T is None else T}, {ACTION_DIM})")
    _check_array(path, demo, key, actions, actions.shape[0], ACTION_DIM)
    out = np.abs(actions) > 1.0 + _ACTION_TOL
    if out.any():
        t, d = (int(v) for v in np.argwhere(out)[0])
        raise DataError(f"{path}: data/{demo}/{key}: value {actions[t, d]:.6g} at timestep {t}, dim {d} "
                        "is outside [-1, 1]")
    return actions


def validate_demo(path: Path, demo: str, grp: h5py.Group,
                  images: bool = True, action_key: str = "actions") -> tuple[np.ndarray, np.ndarray, tuple]:
    """Check one demo against the schema; return ``(actions, proprio, image_shapes)``.

    ``images=False`` (a reader that uses no frame): the camera datasets may be absent (a regeneration
    ``--no-cameras``); present, they are checked as always. ``image_shapes`` is then ``()``.
    ``action_key`` (:data:`ACTION_KEYS`): the labels returned; ``expert_actions`` must match ``actions``' length."""
    if action_key not in ACTION_KEYS:
        raise ValueError(f"action_key {action_key!r}: expected one of {ACTION_KEYS}")
    actions = _read_actions(path, demo, grp, "actions")
    T = actions.shape[0]
    if action_key != "actions":
        actions = _read_actions(path, demo, grp, action_key, T)
    ee = _check_array(path, demo, EE_STATES_KEY,
                      np.asarray(_dataset(path, demo, grp, EE_STATES_KEY)[()], np.float64), T, EE_DIM)
    gr = _check_array(path, demo, GRIPPER_STATES_KEY,
                      np.asarray(_dataset(path, demo, grp, GRIPPER_STATES_KEY)[()], np.float64), T, GRIPPER_DIM)
    shapes = []
    for key in IMAGE_KEYS:
        if not images and key not in grp:
            continue
        ds = _dataset(path, demo, grp, key)
        if ds.ndim != 4 or ds.shape[0] != T or ds.shape[3] != 3 or min(ds.shape[1:3]) < 1:
            raise DataError(f"{path}: data/{demo}/{key}: shape {ds.shape}, expected ({T}, H, W, 3)")
        if ds.dtype != np.uint8:
            raise DataError(f"{path}: data/{demo}/{key}: dtype {ds.dtype}, expected uint8")
        shapes.append((int(ds.shape[1]), int(ds.shape[2])))
    proprio = np.concatenate([ee, gr], axis=1)
    return actions.astype(np.float32), proprio.astype(np.float32), tuple(shapes) if len(shapes) == 2 else ()


def demo_keys(path: Path, data: h5py.Group) -> list[str]:
    """``demo_<i>`` groups sorted by ``i``; anything else under ``data`` is reported, not read."""
    keys, other = [], []
    for k in data.keys():
        m = _DEMO_RE.match(k)
        (keys.append((int(m.group(1)), k)) if m and isinstance(data[k], h5py.Group) else other.append(k))
    if other:
        log.warning("%s: ignoring non-demo entries under data/: %s", path, sorted(other))
    return [k for _, k in sorted(keys)]


def released_refusal(path: Path) -> DataError:
    return DataError(f"{path}: LIBERO's released layout records each observation after its action "
                     "(create_dataset.py), one step off for training; regenerate it "
                     "(scripts/regenerate_libero_dataset.py, OFT's layout) or set data.released_pairing=shift "
                     "(as_stored only for files that already record it before, e.g. the synthetic released layout)")


def pair_released(path: Path, demo: str, actions: np.ndarray, proprio: np.ndarray,
                  pairing: str) -> tuple[np.ndarray, np.ndarray]:
    """Released rows hold (obs after a_j, a_j): ``shift`` pairs obs row k with action row k + 1."""
    if pairing == "refuse":
        raise released_refusal(path)
    if pairing == "shift":
        if len(actions) < 2:
            raise DataError(f"{path}: data/{demo}: {len(actions)} step(s); shifting the released pairing needs 2")
        return actions[1:], proprio[:-1]
    return actions, proprio


def with_object_poses(path: Path, demo: str, grp: h5py.Group, proprio: np.ndarray,
                      objects: tuple[str, ...] | None) -> tuple[np.ndarray, tuple[str, ...]]:
    """``proprio`` with every free object's pose appended (``object_state.py``), read from the demo's
    ``states`` through its ``model_file`` XML; ``objects`` fixes the names (another demo's), None: all."""
    from .object_state import poses_from_states

    where = f"{path}: data/{demo}"
    xml = grp.attrs.get("model_file")
    if xml is None:
        raise DataError(f"{where}: no 'model_file' attribute; object poses are read from 'states' through the "
                        "episode's MuJoCo XML (this project's recorder and regenerator store it on each demo)")
    states = np.asarray(_dataset(path, demo, grp, "states")[()], dtype=np.float64)
    if states.shape[0] != proprio.shape[0]:
        raise DataError(f"{where}/states: {states.shape[0]} rows, expected {proprio.shape[0]} (one per action)")
    try:
        names, poses = poses_from_states(states, _attr_str(xml), objects, where)
    except ValueError as err:
        raise DataError(str(err)) from None
    return np.concatenate([proprio, poses.astype(np.float32)], axis=1), tuple(names)


def scan_file(path: str | os.PathLike, skip_bad_demos: bool = False,
              released_pairing: str = "as_stored", object_poses: bool = False,
              images: bool = True, action_key: str = "actions") -> tuple[list[DemoRecord], int]:
    """Validate every demo of one file; ``(records, number_skipped)``. Bad demos raise unless skipped.

    ``released_pairing`` (released layout only): ``as_stored`` reads rows as they are, ``shift`` pairs each
    observation with the next row's action, ``refuse`` raises (see the module docstring).
    ``object_poses``: append every free object's pose to the proprio (the privileged-state condition); every
    demo of the file must have the same objects.
    ``images``: the camera frames must be there (False: a state-only reader; see :func:`validate_demo`).
    ``action_key``: the dataset the labels come from (:data:`ACTION_KEYS`).
    """
    if released_pairing not in RELEASED_PAIRINGS:
        raise ValueError(f"released_pairing {released_pairing!r}: expected one of {RELEASED_PAIRINGS}")
    path = Path(path)
    try:
        fh = h5py.File(path, "r", locking=False)
    except OSError as e:
        raise DataError(f"{path}: cannot be opened as HDF5 ({e})") from e
    records, skipped = [], 0
    with fh:
        if "data" not in fh or not isinstance(fh["data"], h5py.Group):
            raise DataError(f"{path}: missing top-level group 'data' (holds {sorted(fh.keys())}); "
                            "not a LIBERO demonstration file")
        data = fh["data"]
        instruction, layout = read_instruction(path, data)
        if layout == "released" and released_pairing == "refuse":
            raise released_refusal(path)
        keys = demo_keys(path, data)
        objects: tuple[str, ...] | None = None
        if not keys:
            if not skip_bad_demos:
                raise DataError(f"{path}: data/ holds no demo_<i> groups")
            log.warning("%s: data/ holds no demo_<i> groups; file skipped", path)
        for demo in keys:
            try:
                actions, proprio, shapes = validate_demo(path, demo, data[demo], images, action_key)
                if object_poses:
                    proprio, objects = with_object_poses(path, demo, data[demo], proprio, objects)
                if layout == "released":
                    actions, proprio = pair_released(path, demo, actions, proprio, released_pairing)
            except DataError as e:
                if not skip_bad_demos:
                    raise
                skipped += 1
                log.warning("skipping bad demo: %s", e)
                continue
            records.append(DemoRecord(str(path), demo, instruction, layout, actions, proprio, shapes,
                                      objects or ()))
    return records, skipped


def scan_files(files: Iterable[Path], skip_bad_demos: bool = False,
               released_pairing: str = "as_stored", object_poses: bool = False,
               images: bool = True, action_key: str = "actions") -> list[DemoRecord]:
    """Scan several files; logs the total number of skipped demos. With ``object_poses`` every file must
    have the same objects (one policy input layout)."""
    records, skipped = [], 0
    for f in files:
        r, s = scan_file(f, skip_bad_demos, released_pairing, object_poses, images, action_key)
        if object_poses and records and r and r[0].objects != records[0].objects:
            raise DataError(f"{f}: objects {list(r[0].objects)} differ from {records[0].file}'s "
                            f"{list(records[0].objects)}; one privileged-state policy takes one scene's objects")
        records.extend(r)
        skipped += s
    if skipped:
        log.warning("skip_bad_demos: skipped %d bad demo(s) in total, kept %d", skipped, len(records))
    if not records:
        raise DataError(f"no valid demos in {[str(f) for f in files]}")
    return records
