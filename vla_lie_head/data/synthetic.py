"""A small synthetic dataset in LIBERO's exact schema, with something real (and geometric) to learn.

Each task is one file (``SYNTH_SCENE<k>_<instruction>_demo.hdf5``, as LIBERO's one file per task). A demo:

1. *reach*: from a random start pose ``T_0`` to a target pose ``T_g`` along the SE(3) geodesic, i.e. a
   constant body-frame twist per step ``xi = log(T_0^-1 T_g) / n`` with ``n`` the fewest steps that keep
   ``|omega| <= omega_max`` rad and ``|v| <= v_max`` units per step (the task's speed). This rule is a
   Markov policy of what the images show: the same step ``xi`` follows from the remaining relative pose at
   every step. Gripper open (-1);
2. *close*: ``close_steps`` still actions with gripper +1 (the released layout keeps them all, the
   regenerated one keeps the first, by OFT's no-op rule);
3. *lift*: ``lift_steps`` steps straight up in the world (0.1 m), gripper closed, target carried along.

Actions follow docs/conventions.md section 1-2: ``omega = 0.5 a[3:6]`` rad, ``v = a[0:3]`` controller units, one unit =
``TRANSLATION_SCALE`` = 0.05 m, applied on the right: ``T_{k+1} = T_k exp(omega, 0.05 v)``. Proprio
integrates exactly this (ee pos in metres + axis-angle, gripper qpos ``(w, -w)``). Released-layout demos
also start with up to ``max_leading_noops`` zero actions (LIBERO's demos do), removed in the other layout.
Tasks with ``num_targets=2`` draw two valid targets and go to one at random: a bimodal chunk distribution.
The ground truth sits in extra attributes of each demo group (``target_poses``, ``target_index``,
``num_valid_targets``, ``reach_twist``...). Same config and seed -> byte-identical files.
"""

from __future__ import annotations

import fcntl
import json
import logging
import math
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
from scipy.spatial.transform import Rotation

from vla_lie_head.utils.config import from_dict, to_dict

from .noops import keep_mask
from .synthetic_render import COLORS, render_agentview, render_wrist
from .writer import DemoArrays, check_layout, write_demo, write_released_attrs

log = logging.getLogger(__name__)

TRANSLATION_SCALE = 0.05   # metres per controller unit (robosuite OSC_POSE)
ROT_SCALE = 0.5            # radians per unit of a[3:6]
GRIPPER_OPEN_WIDTH = 0.04
GRIPPER_SPEED = 0.012      # finger travel per step
LIFT_HEIGHT = 0.10
MANIFEST = "synthetic_manifest.json"
_R_DOWN = np.diag([1.0, -1.0, -1.0])   # end effector z pointing at the table


@dataclass
class SyntheticTask:
    instruction: str
    color: str
    num_targets: int = 1
    omega_max: float = 0.2     # rad per step, <= 0.5 keeps |a[3:6]| <= 1
    v_max: float = 0.4         # controller units per step, <= 1

    def __post_init__(self) -> None:
        if self.color not in COLORS:
            raise ValueError(f"SyntheticTask.color {self.color!r}: expected one of {sorted(COLORS)}")
        if not 0 < self.omega_max <= ROT_SCALE or not 0 < self.v_max <= 1.0:
            raise ValueError(f"SyntheticTask {self.instruction!r}: need 0 < omega_max <= {ROT_SCALE} and "
                             f"0 < v_max <= 1 so actions stay in [-1, 1], got {self.omega_max}, {self.v_max}")
        if self.num_targets not in (1, 2):
            raise ValueError(f"SyntheticTask.num_targets must be 1 or 2, got {self.num_targets}")


DEFAULT_TASKS = (
    SyntheticTask("reach the red marker", "red", 1, omega_max=0.12, v_max=0.3),
    SyntheticTask("reach the blue marker quickly", "blue", 1, omega_max=0.45, v_max=0.9),
    SyntheticTask("reach either green marker", "green", 2, omega_max=0.15, v_max=0.35),
    SyntheticTask("reach the yellow marker", "yellow", 1, omega_max=0.25, v_max=0.5),
)


@dataclass
class SyntheticConfig:
    num_demos: int = 25                 # per task
    image_size: int = 64
    layout: str = "regenerated"         # "regenerated" (OFT 256-px no-noop layout) | "released" (LIBERO)
    seed: int = 0
    tasks: tuple = DEFAULT_TASKS
    close_steps: int = 3
    lift_steps: int = 4
    max_leading_noops: int = 2
    compression: str | None = "gzip"
    # Each task's target(s) sit at a nominal pose of the scene (drawn from ``scene_seed``, shared by every
    # split) and each demo jitters it by up to (radians, metres); ``None``: targets drawn anew per demo.
    # Nominal targets make the task learnable in CPU minutes from proprio + instruction + images, while the
    # start-to-target rotations (0.6-2.2 rad) stay large enough for the geometry to matter.
    target_jitter: tuple | None = (0.15, 0.02)
    scene_seed: int = 0

    def __post_init__(self) -> None:
        check_layout(self.layout)
        self.tasks = tuple(t if isinstance(t, SyntheticTask) else from_dict(SyntheticTask, t, "tasks[]")
                           for t in self.tasks)
        if self.num_demos < 1 or self.image_size < 16 or not self.tasks:
            raise ValueError(f"SyntheticConfig: need num_demos >= 1, image_size >= 16 and a task, got "
                             f"{self.num_demos}, {self.image_size}, {len(self.tasks)} tasks")


# --- SE(3) in float64 (numpy, generation only) -----------------------------------------------------
def _hat(w: np.ndarray) -> np.ndarray:
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def _V(w: np.ndarray) -> np.ndarray:
    th = float(np.linalg.norm(w))
    W = _hat(w)
    if th < 1e-5:
        return np.eye(3) + W / 2 + W @ W / 6
    return np.eye(3) + (1 - math.cos(th)) / th ** 2 * W + (th - math.sin(th)) / th ** 3 * W @ W


def se3_exp(omega: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return Rotation.from_rotvec(omega).as_matrix(), _V(omega) @ v


def se3_log(R: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    w = Rotation.from_matrix(R).as_rotvec()
    return w, np.linalg.solve(_V(w), p)


def apply_action(R: np.ndarray, p: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``T exp(omega, v)`` with ``omega = 0.5 a[3:6]``, ``v = 0.05 a[0:3]`` metres (body frame)."""
    dR, dp = se3_exp(ROT_SCALE * np.asarray(a[3:6], float), TRANSLATION_SCALE * np.asarray(a[0:3], float))
    return R @ dR, p + R @ dp


def continuous_quaternions(quat_xyzw: np.ndarray) -> np.ndarray:
    """Signs as a simulator's quaternions have them: continuous along the demo, the first with x >= 0.

    The gripper points down (a half turn about x), where the shortest rotation vector flips between
    +-pi x at every small wobble; LIBERO's proprio does not, and neither must ours.
    """
    q = np.array(quat_xyzw, dtype=np.float64)
    if q[0, 0] < 0:
        q[0] = -q[0]
    for k in range(1, len(q)):
        if np.dot(q[k], q[k - 1]) < 0:
            q[k] = -q[k]
    return q


def robosuite_axis_angle(quat_xyzw: np.ndarray) -> np.ndarray:
    """robosuite's ``quat2axisangle`` (angle ``2 acos(w)`` in [0, 2 pi], no sign flip), as in LIBERO's ee_states."""
    import torch

    from vla_lie_head.geometry import quaternion_to_axis_angle, xyzw_to_wxyz

    q = xyzw_to_wxyz(torch.from_numpy(np.asarray(quat_xyzw, dtype=np.float64)))
    return quaternion_to_axis_angle(q, shortest=False).numpy()


def pose7(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Position + quaternion (x, y, z, w), robosuite's order."""
    return np.concatenate([p, Rotation.from_matrix(R).as_quat()])


# --- one demo ------------------------------------------------------------------------------------
def _random_pose_near(rng: np.random.Generator, R0: np.ndarray, p0: np.ndarray,
                      angle: tuple[float, float], dist: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    d = rng.normal(size=3)
    d /= np.linalg.norm(d)
    R = R0 @ Rotation.from_rotvec(axis * rng.uniform(*angle)).as_matrix()
    return R, p0 + d * rng.uniform(*dist)


_HOME = np.array([0.0, 0.0, 1.0])


def _separated_targets(rng: np.random.Generator, R0: np.ndarray, p0: np.ndarray, angle: tuple[float, float],
                       dist: tuple[float, float], count: int, min_separation: float) -> list:
    """``count`` poses near ``(R0, p0)``, each later one at least ``min_separation`` metres from the first."""
    targets = [_random_pose_near(rng, R0, p0, angle, dist)]
    while len(targets) < count:
        cand = _random_pose_near(rng, R0, p0, angle, dist)
        if np.linalg.norm(cand[1] - targets[0][1]) > min_separation:
            targets.append(cand)
    return targets


def nominal_targets(cfg: SyntheticConfig, index: int, task: SyntheticTask) -> list[tuple[np.ndarray, np.ndarray]]:
    """The task's nominal target pose(s) in the scene: a function of ``scene_seed`` and the task only."""
    rng = np.random.default_rng([cfg.scene_seed, index, 7919])
    return _separated_targets(rng, _R_DOWN, _HOME, (0.6, 2.2), (0.12, 0.25), task.num_targets, 0.15)


def _draw_targets(rng: np.random.Generator, task: SyntheticTask, cfg: SyntheticConfig, R0: np.ndarray,
                  p0: np.ndarray, nominal: list | None) -> list[tuple[np.ndarray, np.ndarray]]:
    if nominal is not None and cfg.target_jitter is not None:
        angle, dist = cfg.target_jitter
        return [_random_pose_near(rng, Rn, pn, (0.0, angle), (0.0, dist)) for Rn, pn in nominal]
    return _separated_targets(rng, R0, p0, (0.4, 2.6), (0.06, 0.3), task.num_targets, 0.12)


def plan_demo(rng: np.random.Generator, task: SyntheticTask, cfg: SyntheticConfig,
              nominal: list | None = None) -> dict:
    """Scene and actions of one demo (before the no-op filter)."""
    p0 = _HOME + rng.uniform(-0.08, 0.08, size=3)
    R0 = _R_DOWN @ Rotation.from_rotvec(rng.normal(size=3) * 0.25).as_matrix()
    targets = _draw_targets(rng, task, cfg, R0, p0, nominal)
    while True:
        distractor = _random_pose_near(rng, R0, p0, (0.0, 3.0), (0.08, 0.32))
        if min(np.linalg.norm(distractor[1] - t[1]) for t in targets) > 0.08:
            break
    choice = int(rng.integers(task.num_targets))
    Rg, pg = targets[choice]
    omega, v_m = se3_log(R0.T @ Rg, R0.T @ (pg - p0))
    v_u = v_m / TRANSLATION_SCALE
    n = max(1, math.ceil(max(np.linalg.norm(omega) / task.omega_max, np.linalg.norm(v_u) / task.v_max) - 1e-9))
    step = np.concatenate([v_u / n, omega / n / ROT_SCALE, [-1.0]])
    lift_v = Rg.T @ np.array([0.0, 0.0, LIFT_HEIGHT / cfg.lift_steps / TRANSLATION_SCALE]) \
        if cfg.lift_steps else np.zeros(3)
    lead = int(rng.integers(0, cfg.max_leading_noops + 1)) if cfg.layout == "released" else 0
    actions = np.concatenate([
        np.tile([0, 0, 0, 0, 0, 0, -1.0], (lead, 1)),
        np.tile(step, (n, 1)),
        np.tile([0, 0, 0, 0, 0, 0, 1.0], (cfg.close_steps, 1)),
        np.tile(np.concatenate([lift_v, [0, 0, 0, 1.0]]), (cfg.lift_steps, 1)),
    ])
    return dict(p0=p0, R0=R0, targets=targets, distractor=distractor, choice=choice, actions=actions,
                reach_steps=n, reach_twist=np.concatenate([omega / n, v_u / n]), tint=rng.uniform(-12, 12, 3))


def rollout(plan: dict, task: SyntheticTask, cfg: SyntheticConfig, other_color: str) -> DemoArrays:
    """Execute the (filtered) actions, rendering each observation *before* its action, as LIBERO."""
    actions = plan["actions"]
    if cfg.layout == "regenerated":
        actions = actions[keep_mask(actions)]
    R, p, w = plan["R0"].copy(), plan["p0"].copy(), GRIPPER_OPEN_WIDTH
    Rg, pg = plan["targets"][plan["choice"]]
    grasped = False
    S, T = cfg.image_size, len(actions)
    agent = np.empty((T, S, S, 3), np.uint8)
    wrist = np.empty((T, S, S, 3), np.uint8)
    Rs, ps, widths = np.empty((T, 3, 3)), np.empty((T, 3)), np.empty(T)
    for k, a in enumerate(actions):
        markers = [(other_color, *plan["distractor"])]
        for j, (Rt, pt) in enumerate(plan["targets"]):
            carried = grasped and j == plan["choice"]
            markers.append((task.color, R if carried else Rt, p if carried else pt))
        # stored upside down, as LIBERO's renderer returns them
        agent[k] = render_agentview(S, plan["tint"], markers, R, p)[::-1, ::-1]
        wrist[k] = render_wrist(S, plan["tint"] * 0.5, markers, R, p, w)[::-1, ::-1]
        Rs[k], ps[k], widths[k] = R, p, w
        R, p = apply_action(R, p, a)
        w = float(np.clip(w + (GRIPPER_SPEED if a[6] < 0 else -GRIPPER_SPEED), 0.0, GRIPPER_OPEN_WIDTH))
        if not grasped and a[6] > 0 and np.linalg.norm(p - pg) < 1e-3:
            grasped = True
    quat = continuous_quaternions(Rotation.from_matrix(Rs).as_quat())   # (x, y, z, w), robosuite's order
    ee = np.concatenate([ps, robosuite_axis_angle(quat)], axis=1)
    grip = np.stack([widths, -widths], axis=1)
    states = np.concatenate([np.arange(T)[:, None], ps, quat, grip], axis=1)
    robot = np.concatenate([grip, ps, quat], axis=1)
    joints = np.concatenate([ee, grip[:, :1]], axis=1)   # a stand-in (7,) joint vector, not physical
    attrs = {
        "synthetic": 1, "num_valid_targets": len(plan["targets"]), "target_index": plan["choice"],
        "target_poses": np.stack([pose7(*t) for t in plan["targets"]]),
        "distractor_pose": pose7(*plan["distractor"]), "start_pose": pose7(plan["R0"], plan["p0"]),
        "reach_twist": plan["reach_twist"], "num_reach_steps": plan["reach_steps"],
        "omega_max": task.omega_max, "v_max": task.v_max, "translation_scale": TRANSLATION_SCALE,
        "rot_scale": ROT_SCALE,
    }
    return DemoArrays(actions=actions, agentview_rgb=agent, eye_in_hand_rgb=wrist, ee_states=ee,
                      gripper_states=grip, joint_states=joints, states=states, robot_states=robot,
                      attrs=attrs, model_file="<synthetic/>")


def task_filename(index: int, task: SyntheticTask) -> str:
    return f"SYNTH_SCENE{index + 1}_{task.instruction.replace(' ', '_')}_demo.hdf5"


def write_task_file(path: Path, index: int, cfg: SyntheticConfig) -> int:
    """One task's file; returns the number of transitions written."""
    task = cfg.tasks[index]
    others = [c for c in COLORS if c not in {t.color for t in cfg.tasks}] or \
        [c for c in COLORS if c != task.color]
    total = 0
    nominal = nominal_targets(cfg, index, task) if cfg.target_jitter is not None else None
    with h5py.File(path, "w", track_order=True) as fh:
        data = fh.create_group("data", track_order=True)
        for i in range(cfg.num_demos):
            rng = np.random.default_rng([cfg.seed, index, i])
            plan = plan_demo(rng, task, cfg, nominal)
            demo = rollout(plan, task, cfg, others[int(rng.integers(len(others)))])
            write_demo(data, f"demo_{i}", demo, cfg.layout, cfg.compression)
            total += len(demo)
        if cfg.layout == "released":
            name = task.instruction.replace(" ", "_")
            write_released_attrs(
                data, env_name="SyntheticReach", problem_name="synthetic_reach", instruction=task.instruction,
                bddl_file_name=f"synthetic/{name}.bddl", bddl_file_content=f"(synthetic task: {task.instruction})",
                env_kwargs={"camera_heights": cfg.image_size, "camera_widths": cfg.image_size,
                            "control_freq": 20}, num_demos=cfg.num_demos, total=total, domain_name="synthetic")
    return total


def generate_dataset(out_dir: str | Path, cfg: SyntheticConfig | None = None) -> list[Path]:
    """Write every task file into ``out_dir`` (then ``synthetic_manifest.json``, last)."""
    cfg = cfg or SyntheticConfig()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    files = []
    for i in range(len(cfg.tasks)):
        final = out / task_filename(i, cfg.tasks[i])
        tmp = final.with_suffix(".hdf5.tmp")
        write_task_file(tmp, i, cfg)
        tmp.replace(final)
        files.append(final)
    manifest = {"config": to_dict(cfg), "files": [f.name for f in files]}
    (out / MANIFEST).write_text(json.dumps(manifest, indent=2))
    log.info("synthetic dataset: %d files in %s (%.1f s)", len(files), out, time.perf_counter() - t0)
    return files


def ensure_demo_dataset(path: str | Path, cfg: SyntheticConfig | None = None, **overrides) -> Path:
    """``path``, after generating the synthetic dataset there unless an identical one is present.

    Safe when several processes call it at once (a lock file serializes them).
    """
    cfg = cfg or SyntheticConfig(**overrides)
    out = Path(path)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / ".synthetic.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        man = out / MANIFEST
        if man.is_file():
            try:
                old = json.loads(man.read_text())
            except ValueError:
                old = {}
            if old.get("config") == json.loads(json.dumps(to_dict(cfg))) and \
                    all((out / f).is_file() for f in old.get("files", [])):
                return out
            for f in old.get("files", []):
                (out / f).unlink(missing_ok=True)
        elif any(out.glob("*.hdf5")):
            raise FileExistsError(f"{out}: holds *.hdf5 files that are not a synthetic dataset; "
                                  "refusing to write the demo dataset over them")
        generate_dataset(out, cfg)
    return out


def copy_dataset(src: str | Path, dst: str | Path) -> Path:
    """Copy a dataset directory's ``*.hdf5`` files (tests mutate copies)."""
    dst = Path(dst)
    dst.mkdir(parents=True, exist_ok=True)
    for f in Path(src).glob("*.hdf5"):
        shutil.copy2(f, dst / f.name)
    return dst
