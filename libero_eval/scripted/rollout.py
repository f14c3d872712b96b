"""One scripted demo from a fresh LIBERO placement, blind: every array the regenerator replays.

The demo starts where a replay starts (``vla_lie_head.data.regenerate``): ``env.seed``, a reset that
places the objects with LIBERO's own samplers, the placement loaded back, 10 settling steps of the dummy
action. The official initial states are never used: the evaluation starts from them, so demos from them
would leak the test set into training. Before every executed action it keeps what LIBERO's
``create_dataset.py`` stores except the images (``ee_states``, ``gripper_states``, ``joint_states``, the
flattened simulator ``states``, ``robot_states``); ``states[0]`` is the placement. No camera is rendered:
a rendered step costs ~10x a blind one here (docs/anchors.md), and the regenerator renders anyway.
With execution noise (``execution_noise``, DART) or a policy takeover (``takeover``, DAgger) ``actions`` holds
what was executed (a replay must reproduce the states) and ``expert_actions`` the expert's clean action at each
of those states (what a policy learns).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..env import EpisodeSpec, TaskEnv
from ..protocol import DUMMY_ACTION, NUM_WAIT_STEPS, derive_seed, postprocess_actions
from .choices import draw
from .execution_noise import ExecutionNoise
from .plans import plan_for
from .policy import ScriptedPolicy
from .takeover import ModeTracker, PolicyDriver, Takeover, load_driver


@dataclass
class Attempt:
    """One recording attempt: a pure function of (record seed, task, index); ``arrays`` only on success."""

    index: int
    seed: int
    success: bool
    steps: int
    choices: dict[str, Any]
    seconds: float
    arrays: Any = None  # vla_lie_head.data.writer.DemoArrays

    def summary(self) -> dict[str, Any]:
        return {"attempt": self.index, "seed": self.seed, "success": self.success, "steps": self.steps,
                "choices": self.choices, "seconds": round(self.seconds, 2)}


def placement_seed(record_seed: int, suite: str, task_id: int, attempt: int) -> int:
    """The ``env.seed`` of attempt ``attempt``: its placement depends on nothing else."""
    return derive_seed("scripted-placement", int(record_seed), suite, int(task_id), int(attempt))


def _quat2axisangle(quat: np.ndarray) -> np.ndarray:
    from robosuite.utils.transform_utils import quat2axisangle

    return np.asarray(quat2axisangle(np.asarray(quat, dtype=np.float64)), dtype=np.float64)


def _keep_observation(rec: dict[str, list], obs: dict[str, np.ndarray], sim_state: np.ndarray) -> None:
    """What LIBERO's ``create_dataset.py`` keeps of the observation before an action (but the images)."""
    rec["states"].append(sim_state)
    rec["robot"].append(np.concatenate([obs["robot0_gripper_qpos"], obs["robot0_eef_pos"], obs["robot0_eef_quat"]]))
    rec["ee"].append(np.concatenate([obs["robot0_eef_pos"], _quat2axisangle(obs["robot0_eef_quat"])]))
    rec["grip"].append(np.asarray(obs["robot0_gripper_qpos"], dtype=np.float64))
    rec["joints"].append(np.asarray(obs["robot0_joint_pos"], dtype=np.float64))


def _takeover_parts(takeover: Takeover, plan: tuple, choices: Any, record_seed: int, task: Any, attempt: int
                    ) -> tuple[ModeTracker | None, PolicyDriver | None, int]:
    """The experts that label, the policy that drives and for how many steps (none, none, 0 without a takeover)."""
    if not takeover.active:
        return None, None, 0
    prefix = takeover.prefix_steps(record_seed, task.suite, task.task_id, attempt)
    driver = PolicyDriver(load_driver(takeover.driver(attempt)), (int(record_seed), task.suite, task.task_id,
                                                                    int(attempt)))
    return ModeTracker(plan, choices), driver, prefix


def record_attempt(env: TaskEnv, record_seed: int, attempt: int, max_steps: int,
                   noise: ExecutionNoise | None = None, takeover: Takeover | None = None) -> Attempt:
    """Roll out attempt ``attempt`` of ``env``'s task with its drawn choices; keep the arrays of a success.

    ``takeover``: a learned policy drives the first steps, the expert labels them and finishes (takeover.py)."""
    from vla_lie_head.data.writer import DemoArrays

    task = env.task
    plan = plan_for(task.name)
    choices = draw(plan, record_seed, task.name, attempt)
    seed = placement_seed(record_seed, task.suite, task.task_id, attempt)
    spec = EpisodeSpec(record_seed, task.suite, task.task_id, attempt, max_steps)
    noise = noise or ExecutionNoise()
    perturb = noise.sampler(record_seed, task.suite, task.task_id, attempt)
    takeover = takeover or Takeover()
    experts, driver, prefix = _takeover_parts(takeover, plan, choices, record_seed, task, attempt)
    policy = None if experts is not None else ScriptedPolicy(choose=lambda _key, _name: choices)
    t0 = time.perf_counter()
    obs, placement = env.reset_placement(seed)
    blind = env.set_camera_rendering(False)
    rec: dict[str, list] = {k: [] for k in ("actions", "labels", "ee", "grip", "joints", "states", "robot")}
    done = False
    try:
        for _ in range(NUM_WAIT_STEPS):
            obs, _ = env.step(DUMMY_ACTION)
        for step in range(max_steps):
            state = env.privileged_state(spec, step)
            if experts is not None:
                if step == prefix:
                    experts.commit()
                label = experts.step(state, task.language)
                driven = driver.action(step, obs, state, task.language) if step < prefix else label
            else:
                chunk = policy.predict_action_chunk({"instruction": [task.language], "privileged": [state]})
                label = driven = postprocess_actions(chunk[0, :1])[0]
            action = perturb.executed(driven, step)
            if experts is not None:
                experts.executed(action)
            _keep_observation(rec, obs, placement if step == 0 else env.sim_state())
            rec["actions"].append(action)
            rec["labels"].append(label)
            obs, done = env.step(action)
            if done:
                break
    finally:
        if blind:
            env.set_camera_rendering(True)
    if experts is not None:  # the labels of the expert the policy's prefix was nearest to (takeover.py)
        choices = experts.commit()
        rec["labels"] = list(experts.chosen_labels())
    out = Attempt(attempt, seed, done, len(rec["actions"]), choices.to_record(plan), time.perf_counter() - t0)
    if experts is not None:
        out.choices.update(takeover_prefix=prefix, driver=takeover.driver(attempt))
    if done:
        out.arrays = DemoArrays(actions=np.stack(rec["actions"]), agentview_rgb=None, eye_in_hand_rgb=None,
                                ee_states=np.stack(rec["ee"]), gripper_states=np.stack(rec["grip"]),
                                joint_states=np.stack(rec["joints"]), states=np.stack(rec["states"]),
                                robot_states=np.stack(rec["robot"]), model_file=env.env.env.sim.model.get_xml(),
                                expert_actions=np.stack(rec["labels"]) if noise.active or experts is not None else None)
    return out
