"""One LIBERO task environment and one episode of the protocol, as a generator.

The episode is written as a generator that yields observation requests and receives action
chunks, so the same code runs inside a worker process (answers come through a pipe) and in a test
(answers come straight from a policy).
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Generator

import numpy as np

from vla_lie_head.processor import upright
from vla_lie_head.utils.camera_sensors import set_camera_rendering

from .headless import prepare_process
from .protocol import (
    CAMERA_KEYS,
    DUMMY_ACTION,
    ENV_RESOLUTION,
    NUM_WAIT_STEPS,
    OPEN_LOOP_STEPS,
    chunk_noise_seed,
    env_seed,
    observation_to_policy_input,
    postprocess_actions,
)
from .suites import TaskInfo, get_init_states


@dataclass(frozen=True)
class EpisodeSpec:
    """Everything that defines an episode apart from the policy."""

    eval_seed: int
    suite: str
    task_id: int
    trial: int
    max_steps: int
    noise_seeding: str = "chunk"  # protocol.NOISE_SEEDINGS: a fresh sampler seed per chunk, or one per episode

    @property
    def env_seed(self) -> int:
        return env_seed(self.eval_seed, self.suite, self.task_id, self.trial)

    def noise_seed(self, chunk_index: int) -> int:
        index = chunk_index if self.noise_seeding == "chunk" else 0  # "episode": chunk 0's seed throughout
        return chunk_noise_seed(self.eval_seed, self.suite, self.task_id, self.trial, index)


@dataclass
class ObsRequest:
    """What a worker asks the policy for: one chunk for one observation."""

    images: np.ndarray  # uint8 (2, H, W, 3) upright
    proprio: np.ndarray  # float32 (8,)
    instruction: str
    noise_seed: int
    # only for a policy that declares ``needs_privileged_state`` (libero_eval.privileged): poses from MuJoCo
    privileged: dict[str, Any] | None = None


@dataclass
class EpisodeOutcome:
    success: bool
    steps: int  # policy steps executed (wait steps not counted)
    seconds: float
    env_seed: int
    actions_sha: str  # digest of every executed action: equal digests = identical rollouts
    state_sha: str  # digest of the final simulator state
    video: str | None = None
    timing: dict[str, float] = field(default_factory=dict)
    # each of the task's BDDL goal predicates -> whether it holds in the final state (success = all of them):
    # how far a failed episode got, e.g. one of the two objects of a "put both" task in the basket
    goals: dict[str, bool] | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class TaskEnv:
    """``OffScreenRenderEnv`` for one task at 256 px with both cameras, plus its initial states."""

    def __init__(self, task: TaskInfo, resolution: int = ENV_RESOLUTION):
        prepare_process()
        # torch (for the proprio's axis-angle) must be loaded before the first GL context: importing
        # torch/torchvision into a process that already holds a Mesa EGL context has segfaulted here.
        import vla_lie_head.geometry.quaternion  # noqa: F401
        from libero.libero.envs import OffScreenRenderEnv

        self.task = task
        self.init_states = np.asarray(get_init_states(task.suite, task.task_id))
        self.env = OffScreenRenderEnv(
            bddl_file_name=task.bddl_file, camera_heights=resolution, camera_widths=resolution
        )
        self._privileged: Any = None

    def privileged_state(self, spec: "EpisodeSpec", chunk_index: int) -> dict[str, Any]:
        """Ground-truth state for a privileged policy, tagged with the episode it belongs to."""
        if self._privileged is None:
            from .privileged import PrivilegedReader

            self._privileged = PrivilegedReader(self.env.env)
        state = self._privileged.read()
        state.update(episode=(spec.eval_seed, spec.suite, spec.task_id, spec.trial), chunk_index=chunk_index,
                     task_name=self.task.name, suite=self.task.suite)
        return state

    def set_camera_rendering(self, on: bool) -> bool:
        """Render the cameras on the next steps (``True``) or skip it (``False``); returns whether skipping works.

        Inside an open-loop chunk only the last observation is used; how the skip keeps every frame the policy
        sees bit-identical: ``vla_lie_head.utils.camera_sensors`` (checked by the tests)."""
        return set_camera_rendering(getattr(self.env, "env", None), on)

    def reset_to(self, trial: int, seed: int) -> dict[str, np.ndarray]:
        """Seed, reset and load initial state ``trial`` (trial i uses init state i, as OFT)."""
        if not 0 <= trial < len(self.init_states):
            raise ValueError(
                f"task {self.task.name!r}: trial {trial} has no initial state (there are {len(self.init_states)})"
            )
        self.env.seed(seed)  # LIBERO: np.random.seed, used by the reset's object placement
        self.env.reset()
        return self.env.set_init_state(self.init_states[trial])

    def reset_placement(self, seed: int) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """Seed, reset with LIBERO's own placement samplers (no official initial state); returns the
        observation and the placement's simulator state.

        The state is loaded back (``set_init_state``), so the episode starts exactly as a replay that
        resets and loads it does (``vla_lie_head.data.regenerate``): a recorded demo's ``states[0]``.
        """
        self.env.seed(seed)
        self.env.reset()
        state = self.sim_state()
        return self.env.set_init_state(state), state

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], bool]:
        obs, _reward, done, _info = self.env.step(np.asarray(action, dtype=np.float64))
        return obs, bool(done)

    def sim_state(self) -> np.ndarray:
        return np.asarray(self.env.get_sim_state(), dtype=np.float64)

    def goal_predicates(self) -> dict[str, bool]:
        """Each goal predicate of the task's BDDL file (``"in alphabet_soup_1 basket_1_contain_region"``) ->
        whether it holds now, evaluated by LIBERO's own predicate code (its success is their conjunction)."""
        domain = self.env.env
        return {" ".join(g): bool(domain._eval_predicate(g)) for g in domain.parsed_problem["goal_state"]}

    def close(self) -> None:
        env, self.env = getattr(self, "env", None), None
        if env is not None:
            env.close()


def _frame(obs: dict[str, np.ndarray]) -> np.ndarray:
    """A video frame: both cameras upright, side by side."""
    return np.concatenate([upright(obs[k]) for k in CAMERA_KEYS], axis=1)


def write_video(frames: list[np.ndarray], path: str | Path, fps: int = 20) -> str:
    """mp4 via imageio-ffmpeg (control runs at 20 Hz, so fps 20 is real time)."""
    import imageio.v2 as imageio

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with imageio.get_writer(str(path), fps=fps, codec="libx264", macro_block_size=1) as writer:
        for f in frames:
            writer.append_data(np.ascontiguousarray(f))
    return str(path)


def run_episode(
    env: TaskEnv,
    spec: EpisodeSpec,
    *,
    gripper_convention: str = "libero",
    proprio_rotation: str = "robosuite",
    video_path: str | None = None,
    trace: list | None = None,
    render_every_step: bool = False,
    privileged: bool = False,
    cameras: bool = True,
) -> Generator[ObsRequest, np.ndarray, EpisodeOutcome]:
    """One episode of the protocol; ``yield`` an observation, receive the chunk ``(H, 7)``.

    ``trace`` (a list) receives ``(action, eef_pos)`` per executed step, for determinism checks.
    ``render_every_step``: render the cameras at every step, not only where an observation is used
    (the frames the policy sees are identical either way; a video needs every frame).
    ``privileged``: attach the simulator's ground truth to each request (a policy that asked for it).
    ``cameras=False``: the policy uses no image, so the cameras are never rendered after the reset
    (the requests carry the reset's stale frames); physics alone is ~30x cheaper than rendering.
    """
    t0 = time.perf_counter()
    seed = spec.env_seed
    obs = env.reset_to(spec.trial, seed)
    t_reset = time.perf_counter()
    skip = not (render_every_step or video_path) and env.set_camera_rendering(False)
    blind = skip and not cameras
    try:
        for i in range(NUM_WAIT_STEPS):  # let objects settle; success is not checked here (as OFT)
            if skip:
                env.set_camera_rendering(i == NUM_WAIT_STEPS - 1 and not blind)
            obs, _ = env.step(DUMMY_ACTION)
        outcome = yield from _policy_loop(env, spec, obs, skip, gripper_convention, proprio_rotation, video_path, trace,
                                          privileged, blind)
    finally:
        if skip:
            env.set_camera_rendering(True)
    outcome.seconds = time.perf_counter() - t0
    outcome.timing["reset_s"] = t_reset - t0
    return outcome


def _policy_loop(
    env: TaskEnv, spec: EpisodeSpec, obs: dict[str, np.ndarray], skip: bool, gripper_convention: str,
    proprio_rotation: str, video_path: str | None, trace: list | None, privileged: bool = False, blind: bool = False,
) -> Generator[ObsRequest, np.ndarray, EpisodeOutcome]:
    frames = [_frame(obs)] if video_path else None
    h = hashlib.sha256()
    steps, chunk_index, success = 0, 0, False
    policy_wait = 0.0
    step_time = 0.0
    while steps < spec.max_steps and not success:
        inp = observation_to_policy_input(obs, proprio_rotation)
        t_ask = time.perf_counter()
        extra = env.privileged_state(spec, chunk_index) if privileged else None
        chunk = yield ObsRequest(inp["images"], inp["proprio"], env.task.language, spec.noise_seed(chunk_index), extra)
        policy_wait += time.perf_counter() - t_ask
        chunk_index += 1
        actions = postprocess_actions(np.asarray(chunk)[:OPEN_LOOP_STEPS], gripper_convention)
        for j, a in enumerate(actions):
            if skip:  # only the chunk's last observation is used (or the one at the step limit: unused)
                env.set_camera_rendering(j == len(actions) - 1 and not blind)
            ts = time.perf_counter()
            obs, done = env.step(a)
            step_time += time.perf_counter() - ts
            steps += 1
            h.update(a.tobytes())
            if trace is not None:
                trace.append((a.copy(), np.asarray(obs["robot0_eef_pos"], dtype=np.float64).copy()))
            if frames is not None:
                frames.append(_frame(obs))
            if done:
                success = True
                break
            if steps >= spec.max_steps:
                break
    state_sha = hashlib.sha256(env.sim_state().tobytes()).hexdigest()[:16]
    video = write_video(frames, video_path) if frames is not None else None
    return EpisodeOutcome(
        success=success,
        steps=steps,
        seconds=0.0,
        env_seed=spec.env_seed,
        actions_sha=h.hexdigest()[:16],
        state_sha=state_sha,
        video=video,
        timing={"step_s": step_time, "policy_wait_s": policy_wait},
        goals=env.goal_predicates(),
    )
