"""LIBERO's released 128-px demos -> the 256-px, no-op-free layout OpenVLA-OFT trains on.

Replays each demo in the simulator, as OFT's ``regenerate_libero_dataset.py`` does:

* one ``OffScreenRenderEnv`` per task (BDDL file from ``libero.libero.benchmark``, cameras at
  ``resolution``), ``env.seed(0)``; per demo ``env.reset()``, ``env.set_init_state(states[0])`` and
  ``wait_steps`` (10) steps of the dummy action ``[0, 0, 0, 0, 0, 0, -1]`` to let objects settle;
* every original action is replayed unless it is a no-op (:mod:`.noops`); the observation *before* each
  kept action is recorded (images, ee pos + axis-angle, gripper and joint positions, sim state);
  the first step records the original ``states[0]`` and ``robot_states[0]``, as OFT does;
* ``cameras=False`` (for a policy that reads no frame): the camera sensors are stubbed, nothing is rendered
  or written but the frames (states, actions and proprio bit-identical to a rendered replay's; ~7x faster on a CPU);
* only demos whose replay ends in success (``done``) are written, under their original key;
* a demo recorded with execution noise (DART) carries ``expert_actions`` (the clean label of each executed
  action): it rides along, step for step with the kept actions (``actions`` stay what is replayed);
* like OFT's, the output's ``data`` group has no attributes (no ``problem_info``): readers take the
  instruction from the file name, which is ``task.language``.

Rendering needs ``MUJOCO_GL`` before robosuite is imported: :func:`configure_headless` sets ``egl``
(Mesa's software EGL also runs on a CPU machine) unless the user chose; ``osmesa`` is the fallback.
The simulator is imported lazily, so this module (and :func:`replay_demo` with any env-like object)
works without LIBERO installed.
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import h5py
import numpy as np
from tqdm.auto import tqdm

from vla_lie_head.utils.atomic import update_json_file
from vla_lie_head.utils.camera_sensors import set_camera_rendering
from vla_lie_head.utils.rendering import configure_headless_rendering

from .noops import NOOP_THRESHOLD, is_noop
from .schema import demo_keys
from .writer import EXPERT_ACTIONS_KEY, DemoArrays, write_demo

log = logging.getLogger(__name__)

DUMMY_ACTION = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0]


@dataclass
class RegenerateConfig:
    resolution: int = 256
    wait_steps: int = 10
    keep_failed: bool = False        # OFT drops demos whose replay fails; True keeps them (debugging, tests)
    noop_threshold: float = NOOP_THRESHOLD
    env_seed: int = 0
    cameras: bool = True             # False: no frames rendered or written (a state-only policy's data)


configure_headless = configure_headless_rendering  # before robosuite is imported


def _quat2axisangle(quat: np.ndarray) -> np.ndarray:
    """robosuite's ``quat2axisangle`` (x, y, z, w) -> axis-angle, the convention of ``ee_states``."""
    from robosuite.utils.transform_utils import quat2axisangle

    return np.asarray(quat2axisangle(np.asarray(quat, dtype=np.float64)), dtype=np.float64)


def replay_demo(env, actions: np.ndarray, states: np.ndarray, robot_states0: np.ndarray,
                cfg: RegenerateConfig,
                quat2axisangle: Callable[[np.ndarray], np.ndarray] = _quat2axisangle,
                expert_actions: np.ndarray | None = None,
                ) -> tuple[DemoArrays, bool, int]:
    """Replay one demo; ``(arrays, success, number of no-ops dropped)``. ``expert_actions`` (one per action)
    are kept where their action is kept."""
    if expert_actions is not None and np.shape(expert_actions) != np.shape(actions):
        raise ValueError(f"replay_demo: expert_actions has shape {np.shape(expert_actions)}, expected the "
                         f"actions' {np.shape(actions)}")
    env.reset()
    if not cfg.cameras:  # after the reset, which rebuilds the sensors; frames are never written either way
        set_camera_rendering(getattr(env, "env", None), False)
    obs = env.set_init_state(states[0])
    done = False
    for _ in range(cfg.wait_steps):
        obs, _, done, _ = env.step(list(DUMMY_ACTION))
    rec: dict[str, list] = {k: [] for k in ("states", "robot_states", "actions", "ee", "grip", "joints",
                                            "agent", "wrist", "labels")}
    dropped = 0
    for i, action in enumerate(np.asarray(actions, dtype=np.float64)):
        prev = rec["actions"][-1] if rec["actions"] else None
        if is_noop(action, prev, cfg.noop_threshold):
            dropped += 1
            continue
        if not rec["states"]:
            rec["states"].append(np.asarray(states[0], dtype=np.float64))
            rec["robot_states"].append(np.asarray(robot_states0, dtype=np.float64))
        else:
            rec["states"].append(np.asarray(env.sim.get_state().flatten(), dtype=np.float64))
            rec["robot_states"].append(np.concatenate([obs["robot0_gripper_qpos"], obs["robot0_eef_pos"],
                                                       obs["robot0_eef_quat"]]))
        rec["actions"].append(action)
        if expert_actions is not None:
            rec["labels"].append(np.asarray(expert_actions[i], dtype=np.float64))
        rec["grip"].append(np.asarray(obs["robot0_gripper_qpos"], dtype=np.float64))
        rec["joints"].append(np.asarray(obs["robot0_joint_pos"], dtype=np.float64))
        rec["ee"].append(np.concatenate([obs["robot0_eef_pos"], quat2axisangle(obs["robot0_eef_quat"])]))
        if cfg.cameras:
            rec["agent"].append(np.asarray(obs["agentview_image"], dtype=np.uint8))
            rec["wrist"].append(np.asarray(obs["robot0_eye_in_hand_image"], dtype=np.uint8))
        obs, _, done, _ = env.step(action.tolist())
    if not rec["actions"]:
        raise ValueError("replay_demo: every action is a no-op; nothing to record")
    arrays = DemoArrays(
        actions=np.stack(rec["actions"]), agentview_rgb=np.stack(rec["agent"]) if cfg.cameras else None,
        eye_in_hand_rgb=np.stack(rec["wrist"]) if cfg.cameras else None, ee_states=np.stack(rec["ee"]),
        gripper_states=np.stack(rec["grip"]), joint_states=np.stack(rec["joints"]),
        states=np.stack(rec["states"]), robot_states=np.stack(rec["robot_states"]),
        expert_actions=np.stack(rec["labels"]) if expert_actions is not None else None,
    )
    return arrays, bool(done), dropped


def regenerate_file(src: str | Path, dst: str | Path, env, cfg: RegenerateConfig, progress: bool = True,
                    **replay_kwargs: Any) -> dict[str, Any]:
    """Replay every demo of ``src`` in ``env`` and write the kept ones to ``dst``; returns a report.

    A file none of whose demos succeeds is not written (the report says so).
    """
    src, dst = Path(src), Path(dst)
    report: dict[str, Any] = {"file": src.name, "demos": {}, "kept": 0, "noops": 0}
    kept: list[tuple[str, DemoArrays]] = []
    with h5py.File(src, "r", locking=False) as fin:
        if "data" not in fin:
            raise ValueError(f"{src}: missing top-level group 'data'; not a LIBERO demonstration file")
        data = fin["data"]
        for key in tqdm(demo_keys(src, data), desc=f"replay {src.name[:48]}", unit="demo", disable=not progress):
            d = data[key]
            for name in ("actions", "states", "robot_states"):
                if name not in d:
                    raise ValueError(f"{src}: data/{key}/{name}: missing (needed for the replay)")
            labels = d[EXPERT_ACTIONS_KEY][()] if EXPERT_ACTIONS_KEY in d else None
            arrays, success, dropped = replay_demo(env, d["actions"][()], d["states"][()],
                                                   d["robot_states"][0], cfg, expert_actions=labels,
                                                   **replay_kwargs)
            # the source demo's attributes ride along (the model XML the privileged-state condition reads
            # object poses through, a scripted demo's choices); the step count changed with the no-ops
            arrays.attrs.update({k: v for k, v in d.attrs.items() if k != "num_samples"})
            report["demos"][key] = {"success": success, "steps": len(arrays), "noops": dropped}
            report["noops"] += dropped
            log.info("%s %s: success=%s, %d steps kept, %d no-ops dropped", src.name, key, success,
                     len(arrays), dropped)
            if success or cfg.keep_failed:
                kept.append((key, arrays))
    report["kept"] = len(kept)
    if not kept:
        log.warning("%s: no demo succeeded on replay; no output file written", src)
        return report
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_suffix(dst.suffix + ".tmp")
    with h5py.File(tmp, "w") as fout:
        out = fout.create_group("data")  # no attributes, as OFT's regenerated files
        for key, arrays in kept:
            write_demo(out, key, arrays, "regenerated", images=cfg.cameras)
    tmp.replace(dst)
    report["output"] = str(dst)
    return report


def make_libero_env(task, resolution: int, seed: int = 0):
    """``OffScreenRenderEnv`` for a ``libero.libero.benchmark`` task, both cameras at ``resolution``."""
    configure_headless()
    from libero.libero import get_libero_path
    from libero.libero.envs import OffScreenRenderEnv

    bddl = os.path.join(get_libero_path("bddl_files"), task.problem_folder, task.bddl_file)
    try:
        env = OffScreenRenderEnv(bddl_file_name=bddl, camera_heights=resolution, camera_widths=resolution)
    except Exception as e:  # an EGL failure shows here; osmesa must be chosen before robosuite's import
        raise RuntimeError(f"cannot build the LIBERO environment for {task.name} with MUJOCO_GL="
                           f"{os.environ.get('MUJOCO_GL')} ({e}); try MUJOCO_GL=osmesa") from e
    env.seed(seed)
    return env


def regenerate_suite(suite: str, raw_dir: str | Path, target_dir: str | Path,
                     cfg: RegenerateConfig | None = None, task_ids: list[int] | None = None) -> dict:
    """Regenerate every task file of a suite (``libero_10`` ...); writes ``<suite>_metainfo.json``."""
    cfg = cfg or RegenerateConfig()
    configure_headless()
    from libero.libero import benchmark

    task_suite = benchmark.get_benchmark_dict()[suite]()
    raw_dir, target_dir = Path(raw_dir), Path(target_dir)
    metainfo = target_dir / f"{suite}_metainfo.json"
    _check_same_config(metainfo, suite, cfg)  # before an hour of replay, not after
    reports = []
    for task_id in (task_ids if task_ids is not None else range(task_suite.n_tasks)):
        task = task_suite.get_task(task_id)
        src = raw_dir / f"{task.name}_demo.hdf5"
        if not src.is_file():
            raise FileNotFoundError(f"{src}: raw demo file of task {task_id} ({task.name}) not found")
        env = make_libero_env(task, cfg.resolution, cfg.env_seed)
        try:
            reports.append(regenerate_file(src, target_dir / src.name, env, cfg))
        finally:
            env.close()
    return merge_metainfo(metainfo, suite, cfg, reports)


def _summary(suite: str, cfg: RegenerateConfig, reports: list[dict]) -> dict:
    return {"suite": suite, "config": dict(cfg.__dict__), "files": reports,
            "demos": sum(len(r["demos"]) for r in reports), "kept": sum(r["kept"] for r in reports),
            "noops": sum(r["noops"] for r in reports)}


def _check_same_config(metainfo: Path, suite: str, cfg: RegenerateConfig) -> dict | None:
    """The summary already in ``metainfo``, refused if it was written for another suite or config."""
    if not metainfo.is_file():
        return None
    try:
        old = json.loads(metainfo.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{metainfo}: not valid JSON ({e}); move it away to regenerate into this directory") from e
    return _check_summary(metainfo, old, suite, cfg)


def _check_summary(metainfo: Path, old: dict | None, suite: str, cfg: RegenerateConfig) -> dict | None:
    if old is None:
        return None
    # a summary written before a config field existed holds that field's default
    theirs = (old.get("suite"), {**RegenerateConfig().__dict__, **(old.get("config") or {})})
    ours = (suite, json.loads(json.dumps(cfg.__dict__)))
    if theirs != ours:
        raise ValueError(f"{metainfo}: this directory holds files regenerated as suite/config {theirs}; this run "
                         f"is {ours}. Use another --target-dir, or the same settings.")
    return old


def merge_metainfo(metainfo: Path, suite: str, cfg: RegenerateConfig, reports: list[dict]) -> dict:
    """Add this run's file reports to the suite's summary and write it; returns the merged summary.

    Several processes may regenerate tasks of one suite into one directory (one task each, side by
    side, since a replay is single-threaded); each keeps the others' files in the summary instead of
    replacing it with its own. A lock makes the read-modify-write one step, and the write is atomic.
    """
    def merged(old: dict) -> dict:
        _check_summary(metainfo, old or None, suite, cfg)
        files = {r["file"]: r for r in old.get("files", [])}
        files.update({r["file"]: r for r in reports})
        return _summary(suite, cfg, [files[name] for name in sorted(files)])

    return update_json_file(metainfo, merged, "the regenerated suite's summary")
