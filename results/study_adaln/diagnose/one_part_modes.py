"""Diagnostic variant of delta: the two modes differ in one part only, so the choice between them rests on that part.

python results/study_adaln/diagnose/one_part_modes.py <rotation|translation> <config> <head> <seed> [key=value ...]

``rotation``: both modes share the translation ``v`` (they differ by their rotations ``omega``); ``translation``: both
share ``omega``. The differing part is redrawn until the modes are delta's ``min_separation`` apart, as the task does
for the whole twist. Then ``chunk_consistency.py``'s measurements (training saved under a name with the variant).
Pilot-local: the study's task is unchanged.
"""
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import chunk_consistency  # noqa: E402
from vla_lie_head.study.poses import uniform_ball  # noqa: E402
from vla_lie_head.study.task_delta import DeltaTask  # noqa: E402


def one_part_modes(differing: slice):
    """A ``DeltaTask._modes`` whose two modes are equal except on the ``differing`` dims (0:3 omega, 3:6 v)."""
    def _modes(self, rng: np.random.Generator, n: int) -> np.ndarray:
        c = self.cfg
        out = np.zeros((n, 2, 6))
        out[:, :, 0:3] = uniform_ball(rng, n, c.omega_max)[:, None]
        out[:, :, 3:6] = uniform_ball(rng, n, c.v_max)[:, None]
        todo = np.arange(n)
        radius = c.omega_max if differing.start == 0 else c.v_max
        while todo.size:
            out[todo, 1, differing] = uniform_ball(rng, todo.size, radius)
            d = np.linalg.norm(out[todo, 0] - out[todo, 1], axis=-1)
            todo = todo[d < c.min_separation]
        return out

    return _modes


if __name__ == "__main__":
    if len(sys.argv) < 5 or sys.argv[1] not in ("rotation", "translation"):
        sys.exit(f"usage: {sys.argv[0]} <rotation|translation> <config> <head> <seed> [key=value ...]")
    variant = sys.argv[1]
    DeltaTask._modes = one_part_modes(slice(0, 3) if variant == "rotation" else slice(3, 6))
    chunk_consistency.main(sys.argv[2:])
