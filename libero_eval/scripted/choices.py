"""The choices a human demonstrator makes that the task leaves open, drawn per demo from a seed.

LIBERO's human demos are multimodal: people pick up either object first and grasp a can from any side.
A scripted expert that always does the same thing gives a unimodal demo distribution, on which a
multimodal action head has nothing to show. So each recorded demo draws, as a pure function of
(record seed, task name, demo index):

* ``order``: which object is put in first (a uniform permutation of the plan's steps; Bernoulli 0.5 for
  the "put both" tasks);
* ``yaw_deg``: per grasp, the turn about world z from the object's canonical grasp among its symmetric
  grasps (``YAW_MODES``): a can's three wrist turns, a box's two grasps across its short side.

The evaluation (``--policy scripted``) uses ``canonical``: the plan's order, every yaw 0.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..protocol import derive_seed
from .pick_place import PickPlace

# Per shape, (yaw in degrees from the canonical grasp, weight). Measured reachable (docs/anchors.md): joint 7
# sits at q7 = 2.36 / 0.79 / -0.79 rad for a can at 0 / 90 / 180 degrees (limits +-2.90), and at 0.79 / -2.36
# for a box at 0 / 180; a can at -90 degrees (q7 = 3.93) is out of reach.
YAW_MODES: dict[str, tuple[tuple[int, float], ...]] = {
    "can": ((0, 1 / 3), (90, 1 / 3), (180, 1 / 3)),
    "box": ((0, 0.5), (180, 0.5)),
}


@dataclass(frozen=True)
class Choices:
    """One demo's choices: ``order`` (indices into the plan, in pick order) and ``yaw_deg`` (per picked step)."""

    order: tuple[int, ...]
    yaw_deg: tuple[int, ...]

    def apply(self, plan: tuple[PickPlace, ...]) -> tuple[PickPlace, ...]:
        """The plan as this demo executes it: reordered, each grasp turned by its yaw."""
        if sorted(self.order) != list(range(len(plan))) or len(self.yaw_deg) != len(plan):
            raise ValueError(f"choices {self} do not fit a plan of {len(plan)} steps")
        return tuple(replace(plan[i], yaw=float(np.deg2rad(y))) for i, y in zip(self.order, self.yaw_deg))

    def to_record(self, plan: tuple[PickPlace, ...]) -> dict[str, Any]:
        """What a demo file stores (``scripted_choices``): the objects in pick order and each grasp's yaw."""
        return {"order": [plan[i].obj for i in self.order], "yaw_deg": list(self.yaw_deg)}

    def to_json(self, plan: tuple[PickPlace, ...]) -> str:
        return json.dumps(self.to_record(plan), sort_keys=True)


def canonical(plan: tuple[PickPlace, ...]) -> Choices:
    """The evaluation's deterministic choices: the plan's order, the canonical grasp of every object."""
    return Choices(tuple(range(len(plan))), (0,) * len(plan))


def _uniform(*parts: Any) -> float:
    """A number in [0, 1) that is a pure function of ``parts`` (the same on every machine and numpy)."""
    return derive_seed(*parts) / float(2**31 - 1)


def _pick(modes: tuple[tuple[int, float], ...], u: float) -> int:
    edges = np.cumsum([w for _, w in modes])
    return modes[min(int(np.searchsorted(edges / edges[-1], u, side="right")), len(modes) - 1)][0]


def draw(plan: tuple[PickPlace, ...], record_seed: int, task_name: str, demo_index: int) -> Choices:
    """The choices of demo ``demo_index`` of ``task_name`` under ``record_seed``."""
    key = ("scripted-choices", int(record_seed), task_name, int(demo_index))
    order = tuple(sorted(range(len(plan)), key=lambda i: _uniform(*key, "order", i)))
    yaws = tuple(_pick(YAW_MODES[plan[i].shape], _uniform(*key, "yaw", i)) for i in order)
    return Choices(order, yaws)
