"""Pick an object from above and drop it into a container: a phase machine over privileged state.

Every decision reads the simulator's ground truth (object box, container region), so the expert
re-plans from wherever the world is: a grasp that slipped is retried from the approach, a
container that moved is followed. Heights are derived from collision boxes, never hard-coded per
scene, so one plan serves the same object in every scene it appears in.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from .motion import CLOSE, OPEN, eef_yaw, servo_action, wrap_angle, wrist_yaw_error, yaw_rotation

HOVER = 0.10  # m above the object's top before descending
CARRY_CLEARANCE = 0.05  # m between the carried object's bottom and the container's top
GRASP_BELOW_TOP = 0.035  # m: fingertip centre this far under the object's top (cans, bottles)
GRASP_ABOVE_BOTTOM = {"can": 0.015, "box": 0.010}  # m: ... but at least this far over its bottom (flat boxes)
YAW_STEP = 0.4  # rad: the wrist turns toward the grasp yaw in steps this large (< pi: the way is unambiguous)
YAW_TOL = 0.05  # rad: the descent starts once the wrist is this close to the grasp yaw
SHAPES = ("can", "box")
CLOSE_STEPS = 12  # the Panda gripper closes in about 10 control steps
RELEASE_STEPS = 10
LIFTED = 0.03  # m an object must rise with the eef to count as held
MAX_RETRIES = 3


@dataclass(frozen=True)
class PickPlace:
    """Put object ``obj`` (a BDDL object name) into region ``region`` (a site, e.g. basket_1_contain_region).

    ``shape``: ``can`` (round about world z: any yaw grasps it; the canonical yaw is 0, fingers along world x)
    or ``box`` (the fingers must close across its shorter horizontal side, read from its body-frame box).
    ``yaw``: the grasp's turn about world z from that canonical grasp (a demonstrator's choice, ``choices``).
    """

    obj: str
    container: str
    region: str
    shape: str = "can"
    yaw: float = 0.0

    def __post_init__(self) -> None:
        if self.shape not in SHAPES:
            raise ValueError(f"PickPlace({self.obj!r}).shape: expected one of {list(SHAPES)}, got {self.shape!r}")


@dataclass
class PhaseState:
    phase: str = "approach"
    steps: int = 0
    retries: int = 0
    grasp_z: float = 0.0
    obj_z0: float = 0.0
    offset: float = 0.0  # eef z - object bottom while carrying
    grasp_yaw: float | None = None  # world yaw of the fingers for this grasp (held from the descent on)
    grasp_xy: np.ndarray | None = None  # eef xy when the fingers closed: the lift goes straight up from it
    log: list[str] = field(default_factory=list)

    def goto(self, phase: str) -> None:
        self.log.append(phase)
        self.phase, self.steps = phase, 0


def _obj(state: dict[str, Any], name: str) -> dict[str, np.ndarray]:
    try:
        return state["objects"][name]
    except KeyError:
        raise KeyError(f"scripted expert: object {name!r} is not in this scene (has {sorted(state['objects'])})") from None


def _site(state: dict[str, Any], name: str) -> dict[str, np.ndarray]:
    try:
        return state["sites"][name]
    except KeyError:
        raise KeyError(f"scripted expert: region {name!r} is not in this scene (has {sorted(state['sites'])})") from None


def canonical_yaw(task: PickPlace, obj: dict[str, np.ndarray], previous: float | None) -> float:
    """The world yaw of the canonical grasp: 0 for a can; for a box the fingers along its shorter horizontal
    body axis, in [0, pi) at first, afterwards the one of the two equivalent yaws nearest ``previous``."""
    if task.shape == "can":
        return 0.0
    rot, half = obj["box_rot"], obj["box_half"]
    horizontal = np.argsort(np.abs(rot[2]))[:2]  # the two body axes closest to the table's plane
    axis = rot[:, min(horizontal, key=lambda i: half[i])]
    yaw = float(np.arctan2(axis[1], axis[0]) % np.pi)
    if previous is not None and abs(wrap_angle(yaw + np.pi - previous)) < abs(wrap_angle(yaw - previous)):
        yaw += np.pi
    return yaw


def _wrist_rotation(task: PickPlace, ps: PhaseState, state: dict[str, Any],
                    obj: dict[str, np.ndarray]) -> tuple[np.ndarray, float]:
    """The wrist's next orientation (a bounded turn toward the grasp yaw) and the yaw still to turn; the grasp
    yaw follows the object until the descent starts, then holds."""
    arm = state["arm"]
    yaw_now = eef_yaw(state["eef"]["quat"])
    if ps.phase == "approach":
        base = canonical_yaw(task, obj, None if ps.grasp_yaw is None else ps.grasp_yaw - task.yaw)
        ps.grasp_yaw = base + task.yaw
    yaw_err = wrist_yaw_error(ps.grasp_yaw, yaw_now, arm["qpos"][6], arm["lo"][6], arm["hi"][6])
    return yaw_rotation(yaw_now + float(np.clip(yaw_err, -YAW_STEP, YAW_STEP))), yaw_err


def _near(eef: np.ndarray, xy: np.ndarray, z: float, tol_xy: float, tol_z: float) -> bool:
    return bool(np.linalg.norm(eef[:2] - xy) < tol_xy and abs(eef[2] - z) < tol_z)


Servo = Callable[..., np.ndarray]  # servo(xy, z, grip, speed=1.0): the action toward (xy, z) with the wrist's rot


def pick_place_step(task: PickPlace, ps: PhaseState, state: dict[str, Any]) -> tuple[np.ndarray, bool]:
    """One action of ``task`` from ``state``; returns (action, finished)."""
    eef, quat = state["eef"]["pos"], state["eef"]["quat"]
    obj = _obj(state, task.obj)
    region = _site(state, task.region)
    top = _obj(state, task.container)["aabb_hi"][2]
    ps.steps += 1
    rot, yaw_err = _wrist_rotation(task, ps, state, obj)

    def servo(xy: np.ndarray, z: float, grip: float, speed: float = 1.0) -> np.ndarray:
        return servo_action(eef, quat, np.array([xy[0], xy[1], z]), rot, grip, speed)

    if ps.phase in ("approach", "descend", "close"):
        return _grasp_phase(task, ps, eef, obj, yaw_err, servo), False
    return _carry_phase(ps, eef, obj, region, top + CARRY_CLEARANCE + ps.offset, servo)


def _grasp_phase(task: PickPlace, ps: PhaseState, eef: np.ndarray, obj: dict[str, np.ndarray], yaw_err: float,
                 servo: Servo) -> np.ndarray:
    """Over the object with the wrist turned, down to the grasp height, the fingers closed."""
    lo, hi = obj["aabb_lo"], obj["aabb_hi"]
    centre = (lo[:2] + hi[:2]) / 2.0
    p = ps.phase
    if p == "approach":
        z = max(hi[2] + HOVER, eef[2] if np.linalg.norm(eef[:2] - centre) > 0.05 else 0.0)
        over = _near(eef, centre, hi[2] + HOVER, 0.01, 0.03) or (np.linalg.norm(eef[:2] - centre) < 0.01
                                                                  and eef[2] > hi[2])
        if over and abs(yaw_err) < YAW_TOL:
            ps.grasp_z = max(hi[2] - GRASP_BELOW_TOP, lo[2] + GRASP_ABOVE_BOTTOM[task.shape])
            ps.goto("descend")
        return servo(centre, z, OPEN)
    if p == "descend":
        if _near(eef, centre, ps.grasp_z, 0.008, 0.006) or ps.steps > 60:
            ps.obj_z0 = lo[2]
            ps.goto("close")
        return servo(centre, ps.grasp_z, OPEN, 0.6)
    if ps.steps >= CLOSE_STEPS:  # close
        ps.offset = eef[2] - lo[2]
        ps.grasp_xy = eef[:2].copy()
        ps.goto("lift")
    return servo(eef[:2], ps.grasp_z, CLOSE, 0.3)


def _carry_phase(ps: PhaseState, eef: np.ndarray, obj: dict[str, np.ndarray], region: dict[str, np.ndarray],
                 carry_z: float, servo: Servo) -> tuple[np.ndarray, bool]:
    """Up (or back to the approach if the object stayed behind), over the region, down, open, away."""
    lo = obj["aabb_lo"]
    centre = (lo[:2] + obj["aabb_hi"][:2]) / 2.0
    p = ps.phase
    if p == "lift":
        if eef[2] > ps.grasp_z + 0.06 and lo[2] < ps.obj_z0 + LIFTED:  # the object stayed behind
            ps.retries += 1
            ps.goto("approach" if ps.retries <= MAX_RETRIES else "give_up")
            return servo(eef[:2], eef[2] + 0.05, OPEN), False
        if eef[2] > carry_z - 0.02:
            ps.goto("transport")
        # aimed at the grasp's xy, not the eef's own: near the base the elbow meets its limit in the lift and the
        # arm drifts; holding "where it is" would keep the drift, this servo takes it back
        return servo(ps.grasp_xy if ps.grasp_xy is not None else eef[:2], carry_z, CLOSE), False
    if p == "transport":
        target = region["pos"][:2] + (eef[:2] - centre)  # the object's centre over the region's centre
        if np.linalg.norm(centre - region["pos"][:2]) < 0.015:
            ps.goto("lower")
        return servo(target, carry_z, CLOSE), False
    if p == "lower":
        release_z = region["pos"][2] + ps.offset  # object bottom at the region's centre height
        target = region["pos"][:2] + (eef[:2] - centre)
        if abs(eef[2] - release_z) < 0.01 or ps.steps > 40:
            ps.goto("release")
        return servo(target, release_z, CLOSE, 0.6), False
    if p == "release":
        if ps.steps >= RELEASE_STEPS:
            ps.goto("retreat")
        return servo(eef[:2], eef[2], OPEN, 0.3), False
    if p == "retreat":
        done = eef[2] > carry_z - 0.02 or ps.steps > 30
        return servo(eef[:2], carry_z, OPEN), done
    # give_up: hold still, open (the episode runs out its step limit and counts as a failure)
    return servo(eef[:2], eef[2], OPEN, 0.3), False
