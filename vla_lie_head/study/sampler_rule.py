"""The score heads' sampler settings by one rule, stated before any run and the same for every task.

Why a rule: issue 9's settings (sigma_max = 1 and a Gaussian data prior for every geometry) favoured some
geometries. Driven by an exact denoiser they gave keypose floors from 0.011 (so3xr3) to 0.097 (euclidean):
flat axis-angle's state std is 2.14 rad there, so s_1 = 1 broke the sampler's own premise that the t = 1
level be a few data stds wide. The rule, per geometry and task, from the training targets alone:

* ``sigma_max = data_stds * max_d std_d``: a few data stds of the geometry's *own* state (the largest of its
  per-coordinate stds, so every coordinate is covered);
* capped, for the geometries that noise the rotation on SO(3) (``lie``, ``so3xr3``), where their noising
  map stops being one-to-one: ``z -> exp(s z_omega)`` is one-to-one while ``|s z_omega| < pi``; with
  ``z_omega ~ N(0, I_3)`` that holds with probability ``group_coverage`` for
  ``s <= pi / chi_3^{-1}(group_coverage)`` (0.933 at 0.99). Beyond it the noise a clean estimate inverts is
  no longer the one that was added, so a larger s_1 would not be the same diffusion;
* the prior is the geometry's own t = 1 marginal, ``perturb(x0, eps, s_1)`` with ``x0`` drawn from the
  training states (``prior: marginal``), exact in every geometry (no Gaussian approximation).

``sigma_min`` and K stay the study's, equal for every head. The stds come from a fixed reference draw of the
task's truth (``reference_states``: 4096 observations, one true chunk each, its own seed), not from a run's
training pool, so the rule gives one sigma_max per task and geometry whatever the training seed (and the seeds
of an ensemble share one schedule).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats as sps

import torch

from vla_lie_head.geometry import ActionGeometry
from vla_lie_head.heads.targets import target_to_state

RULE_SEED = 6_000_007
RULE_SCENES = 4096


@dataclass
class SamplerRule:
    data_stds: float = 3.0         # s_1 in units of the largest std of the geometry's own state
    group_coverage: float = 0.99   # P(|s_1 z_omega| < pi) the cap keeps for SO(3)-noised rotations
    prior: str = "marginal"

    def __post_init__(self) -> None:
        if not self.data_stds > 0:
            raise ValueError(f"study.sampler_rule.data_stds must be > 0, got {self.data_stds}")
        if not 0.0 < self.group_coverage < 1.0:
            raise ValueError(f"study.sampler_rule.group_coverage must be in (0, 1), got {self.group_coverage}")
        if self.prior not in ("marginal", "data", "standard"):
            raise ValueError(f"study.sampler_rule.prior must be marginal, data or standard, got {self.prior!r}")

    @property
    def group_cap(self) -> float:
        return math.pi / float(sps.chi(3).ppf(self.group_coverage))

    def sigma_max(self, geometry: ActionGeometry, state_std: np.ndarray) -> float:
        s = self.data_stds * float(np.max(state_std))
        return min(s, self.group_cap) if geometry.is_lie_group else s

    def settings(self, geometry: ActionGeometry, state_std: np.ndarray) -> dict[str, Any]:
        """The score-head config entries the rule sets."""
        return {"sigma_max": round(self.sigma_max(geometry, state_std), 6), "prior": self.prior}


def reference_states(task, geometry: ActionGeometry) -> torch.Tensor:
    """The rule's data: ``RULE_SCENES`` observations of ``task`` with one true chunk each, drawn from ``RULE_SEED``,
    in the geometry's state coordinates (float64)."""
    rng = np.random.default_rng(RULE_SEED)
    actions = task.sample_truth(task.draw_scenes(RULE_SCENES, rng), 1, rng)[:, 0]
    return target_to_state(geometry, torch.as_tensor(actions, dtype=torch.float64), task.target)


__all__ = ["SamplerRule", "reference_states"]
