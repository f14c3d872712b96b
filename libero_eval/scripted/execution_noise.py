"""DART-style execution noise for the scripted expert: perturb what is executed, keep what is taught.

Behaviour cloning from a perfect expert sees only the expert's own states; a learned policy drifts off
them and, having never seen a miss, does not recover (measured here, issue 23: v3's failed episodes close
the gripper beside the can and carry it empty to the basket). DART (Laskey et al., 2017) injects noise
into the *executed* action while the demo keeps the expert's *clean* action at every visited state as
the label, so the data covers perturbed states with the expert's correction there, and no perturbation
is ever taught. The expert's phase machine re-plans from ground truth every step, so a perturbed grasp
that misses is retried, and the retry is in the data too.

The perturbation is held constant over ``hold`` steps (default 8, OFT's open-loop chunk): a learned
chunk's error is correlated over the chunk it executes blind, and an i.i.d. per-step perturbation is
mostly cancelled by the next step's proportional servo before the arm has moved. Only the six motion
dimensions are perturbed (the gripper command is binary and stays the expert's); the result is clipped
to the controller's [-1, 1]. The noise of attempt k is a pure function of (record seed, task, k).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..protocol import derive_seed

MOTION_DIMS = 6  # OSC_POSE: 3 position + 3 rotation; dimension 6 is the gripper


@dataclass(frozen=True)
class ExecutionNoise:
    """``sigma``: standard deviation per motion dimension, in action units (0.05 m, 0.5 rad per unit);
    ``hold``: steps each draw is held for."""

    sigma: float = 0.0
    hold: int = 8

    def __post_init__(self) -> None:
        if not np.isfinite(self.sigma) or self.sigma < 0:
            raise ValueError(f"ExecutionNoise.sigma: expected a finite value >= 0, got {self.sigma}")
        if self.hold < 1:
            raise ValueError(f"ExecutionNoise.hold: expected >= 1 step, got {self.hold}")

    @property
    def active(self) -> bool:
        return self.sigma > 0

    def sampler(self, record_seed: int, suite: str, task_id: int, attempt: int) -> "NoiseSampler":
        seed = derive_seed("scripted-execution-noise", int(record_seed), suite, int(task_id), int(attempt))
        return NoiseSampler(self, np.random.default_rng(seed))


class NoiseSampler:
    """One attempt's perturbations, step by step (a new draw every ``hold`` steps)."""

    def __init__(self, noise: ExecutionNoise, rng: np.random.Generator):
        self.noise, self.rng = noise, rng
        self._current = np.zeros(MOTION_DIMS)

    def executed(self, label: np.ndarray, step: int) -> np.ndarray:
        """The action to execute at ``step`` for the expert's ``label`` (the label itself is left as it is)."""
        out = np.array(label, dtype=np.float64, copy=True)
        if not self.noise.active:
            return out.astype(np.asarray(label).dtype)
        if step % self.noise.hold == 0:
            self._current = self.rng.normal(0.0, self.noise.sigma, MOTION_DIMS)
        out[:MOTION_DIMS] = np.clip(out[:MOTION_DIMS] + self._current, -1.0, 1.0)
        return out.astype(np.asarray(label).dtype)
