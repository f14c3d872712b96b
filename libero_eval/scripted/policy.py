"""The scripted expert as a harness policy: one phase machine per running episode."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Iterable

import numpy as np

from .choices import Choices, canonical
from .motion import OPEN
from .pick_place import PhaseState, PickPlace, pick_place_step
from .plans import plan_for


@dataclass
class _Episode:
    plan: tuple[PickPlace, ...]
    index: int = 0
    phase: PhaseState = field(default_factory=PhaseState)


class ScriptedPolicy:
    """Closed loop: answers each request with a chunk of ``chunk_len`` actions (default 1, so every
    step is re-planned from fresh ground truth; the harness executes at most 8 open loop).

    ``choose(episode key, task name) -> Choices`` sets each episode's order and grasp yaws (``choices``);
    by default every episode takes ``choices.canonical``, so the evaluation is deterministic."""

    gripper_convention = "libero"  # the harness's seam (libero_eval.policies.ChunkPolicy): -1 open, +1 close
    needs_privileged_state = True  # the runner attaches libero_eval.privileged's state to each request
    needs_images = False  # ... and does not render the cameras for it
    MAX_EPISODES = 256  # phase machines kept (more than any number of workers)

    def __init__(self, chunk_len: int = 1, choose: Callable[[tuple, str], Choices] | None = None):
        if chunk_len < 1:
            raise ValueError(f"chunk_len: expected >= 1, got {chunk_len}")
        self.chunk_len = chunk_len
        self.choose = choose or (lambda _key, name: canonical(plan_for(name)))
        self._episodes: dict[tuple, _Episode] = {}

    def check_tasks(self, task_names: Iterable[str]) -> None:
        """Refuse, before any episode runs, a task without a plan."""
        for name in task_names:
            plan_for(name)

    def predict_action_chunk(self, batch: dict[str, Any]) -> np.ndarray:
        states = batch.get("privileged")
        if states is None or len(states) != len(batch["instruction"]):
            raise ValueError("scripted expert: the batch carries no 'privileged' state (the runner attaches it to "
                             "policies with needs_privileged_state = True)")
        return np.stack([self._chunk(s) for s in states]).astype(np.float32)

    def _chunk(self, state: dict[str, Any]) -> np.ndarray:
        key = tuple(state["episode"])
        if state["chunk_index"] == 0 or key not in self._episodes:
            if len(self._episodes) >= self.MAX_EPISODES:  # finished episodes are never announced: drop the oldest
                del self._episodes[next(iter(self._episodes))]
            self._episodes.pop(key, None)
            plan = plan_for(state["task_name"])
            self._episodes[key] = _Episode(self.choose(key, state["task_name"]).apply(plan))
        ep = self._episodes[key]
        actions = []
        for _ in range(self.chunk_len):
            actions.append(self._step(ep, state))
        return np.stack(actions)

    def _step(self, ep: _Episode, state: dict[str, Any]) -> np.ndarray:
        if ep.index >= len(ep.plan):  # every step done but no success yet: hold, open
            a = np.zeros(7, dtype=np.float32)
            a[-1] = OPEN
            return a
        action, finished = pick_place_step(ep.plan[ep.index], ep.phase, state)
        if finished:
            ep.index, ep.phase = ep.index + 1, PhaseState()
        return action

    def phases(self, episode: tuple) -> list[str]:
        """The phase log of an episode (debugging and tests)."""
        ep = self._episodes.get(tuple(episode))
        return list(ep.phase.log) if ep else []
