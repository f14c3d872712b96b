"""Policy takeover (DAgger): a learned policy drives, the expert labels every state and then takes over.

DART (``execution_noise``) perturbs the expert's own trajectories; a learned policy still drifts into states
no perturbation of the expert reaches (measured, issue 23: v4's policies close beside a can, retry, miss
again). DAgger (Ross et al., 2011) labels the *learner's* states with the expert's action. Here an attempt is
driven by a learned policy for its first ``K`` steps (its chunks executed open loop, as the harness does),
then by the expert, which must finish the task from wherever the policy left the world (the attempt is kept
only if it does, so every demo replays to a success through the regenerator). ``expert_actions`` holds the
expert's clean action at every state, the policy's and its own; ``actions`` what was executed.

**Mode-consistent labels.** The expert's free choices (which object first, each can's grasp yaw:
``choices``) are modes; a label that heads for the other can than the one the policy is reaching for is a
valid expert action but teaches a mean of two modes. So one expert phase machine runs per combination of
choices, all fed the same states, and the attempt's labels come from the combination whose actions were
closest (L1 over the motion dimensions, summed over the prefix) to what the policy executed: the expert the
policy was most plausibly imitating. It is the one that takes over. With no prefix the drawn choices stand.

``K`` is a multiple of the chunk, drawn uniformly from ``1 .. max_prefix_chunks`` chunks; the driver of
attempt ``k`` is ``drivers[k % len(drivers)]`` (several policies: the data covers the states of each). Both,
and every policy sample's seed, are pure functions of (record seed, task, attempt).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..protocol import OPEN_LOOP_STEPS, derive_seed, postprocess_actions
from .choices import YAW_MODES, Choices
from .pick_place import PickPlace
from .policy import ScriptedPolicy

MOTION_DIMS = 6


@dataclass(frozen=True)
class Takeover:
    """``drivers``: policy directories (none: no takeover); ``max_prefix_chunks``: the longest prefix."""

    drivers: tuple[str, ...] = ()
    max_prefix_chunks: int = 40

    def __post_init__(self) -> None:
        if self.max_prefix_chunks < 1:
            raise ValueError(f"Takeover.max_prefix_chunks: expected >= 1, got {self.max_prefix_chunks}")
        for d in self.drivers:
            if not (Path(d) / "config.json").is_file():
                raise FileNotFoundError(f"takeover driver {d}: not a policy directory (no config.json)")

    @property
    def active(self) -> bool:
        return bool(self.drivers)

    def driver(self, attempt: int) -> str:
        return self.drivers[int(attempt) % len(self.drivers)]

    def prefix_steps(self, record_seed: int, suite: str, task_id: int, attempt: int) -> int:
        """Steps the policy drives in attempt ``attempt`` (a whole number of chunks, at least one)."""
        u = derive_seed("scripted-takeover-prefix", int(record_seed), suite, int(task_id), int(attempt))
        return OPEN_LOOP_STEPS * (1 + u % self.max_prefix_chunks)

    def identity(self) -> dict[str, Any]:
        """What the attempts depend on: each driver's weights (by fingerprint) and the prefix rule."""
        from ..identity import fingerprint_directory

        return {"drivers": [{"path": d, "fingerprint": fingerprint_directory(d)} for d in self.drivers],
                "max_prefix_chunks": self.max_prefix_chunks}


def all_choices(plan: tuple[PickPlace, ...]) -> list[Choices]:
    """Every combination of the plan's free choices (orders x per-object yaw modes), in a fixed order."""
    out = []
    for order in itertools.permutations(range(len(plan))):
        for yaws in itertools.product(*(tuple(y for y, _ in YAW_MODES[plan[i].shape]) for i in order)):
            out.append(Choices(tuple(order), tuple(yaws)))
    return out


class ModeTracker:
    """One expert phase machine per choice combination, all fed the same states; each one's labels and its
    distance to what was executed. ``commit`` keeps the nearest one (``default`` wins a tie)."""

    def __init__(self, plan: tuple[PickPlace, ...], default: Choices):
        self.candidates = [default] + [c for c in all_choices(plan) if c != default]
        self.experts = [ScriptedPolicy(choose=lambda _k, _n, c=c: c) for c in self.candidates]
        self.labels: list[list[np.ndarray]] = [[] for _ in self.candidates]
        self.distance = np.zeros(len(self.candidates))
        self.chosen: int | None = None

    def step(self, state: dict[str, Any], language: str) -> np.ndarray:
        """Every live machine's label at ``state``; returns the committed one's (the default's before)."""
        live = range(len(self.candidates)) if self.chosen is None else [self.chosen]
        for i in live:
            chunk = self.experts[i].predict_action_chunk({"instruction": [language], "privileged": [state]})
            self.labels[i].append(postprocess_actions(chunk[0, :1])[0])
        return self.labels[0 if self.chosen is None else self.chosen][-1]

    def executed(self, action: np.ndarray) -> None:
        """Charge every machine for the distance between its latest label and the executed action."""
        if self.chosen is None:
            for i, lab in enumerate(self.labels):
                self.distance[i] += float(np.abs(lab[-1][:MOTION_DIMS] - action[:MOTION_DIMS]).sum())

    def commit(self) -> Choices:
        if self.chosen is None:
            self.chosen = int(np.argmin(self.distance))  # argmin's first minimum: the default on a tie
        return self.candidates[self.chosen]

    def chosen_labels(self) -> np.ndarray:
        self.commit()
        return np.stack(self.labels[self.chosen])  # type: ignore[index]


class PolicyDriver:
    """A learned policy as the executor of the prefix: one chunk per ``OPEN_LOOP_STEPS`` steps."""

    def __init__(self, policy: Any, seed_parts: tuple):
        self.policy, self.seed_parts = policy, seed_parts
        self.chunk: np.ndarray | None = None

    def action(self, step: int, obs: dict[str, np.ndarray], state: dict[str, Any], language: str) -> np.ndarray:
        from ..protocol import observation_to_policy_input

        if step % OPEN_LOOP_STEPS == 0:
            inp = observation_to_policy_input(obs)
            seed = derive_seed("scripted-takeover-policy", *self.seed_parts, step // OPEN_LOOP_STEPS)
            batch = {"images": inp["images"][None], "proprio": inp["proprio"][None], "instruction": [language],
                     "noise_seed": [seed], "privileged": [state]}
            raw = np.asarray(self.policy.predict_action_chunk(batch), dtype=np.float64)[0, :OPEN_LOOP_STEPS]
            self.chunk = postprocess_actions(raw, getattr(self.policy, "gripper_convention", "libero"))
        assert self.chunk is not None
        return self.chunk[step % OPEN_LOOP_STEPS]


_POLICIES: dict[str, Any] = {}  # a worker's loaded drivers


def load_driver(path: str) -> Any:
    """The driver policy at ``path``, loaded once per worker process."""
    if path not in _POLICIES:
        from vla_lie_head.policy import VLAPolicy

        policy = VLAPolicy.from_pretrained(Path(path), map_location="cpu")
        if not getattr(policy, "needs_privileged_state", False) or getattr(policy, "needs_images", True):
            raise ValueError(f"takeover driver {path}: the recorder renders no camera, so a driver must be a "
                             "privileged-state policy (needs_privileged_state, no images)")
        _POLICIES[path] = policy
    return _POLICIES[path]
