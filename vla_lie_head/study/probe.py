"""A linear probe: do the features a head is conditioned on carry ``delta``'s two modes?

Why: on ``delta`` (the negative control) the score heads of issue 9 sampled a blob near the marginal. A
least-squares linear read-out of the encoder's features recovered the two mode twists only to ~0.10 rad /
0.12 units, which pointed at the conditioning as the bottleneck. This measures that read-out for every
trained delta run: features of fresh scenes -> the 12 numbers of the two modes' (omega, v), fitted on one
set of scenes and scored (RMS) on another.
"""

from __future__ import annotations

import numpy as np
import torch

from .task_delta import DeltaTask

PROBE_SEED = 8_000_011


def mode_probe(policy, task: DeltaTask, seed: int, n_fit: int = 4096, n_test: int = 1024) -> dict[str, float]:
    """RMS error of a linear read-out of ``policy.encoder``'s features to the modes: rotation (rad), translation."""
    rng = np.random.default_rng(PROBE_SEED + seed)
    fit, test = task.draw_scenes(n_fit, rng), task.draw_scenes(n_test, rng)

    def design(scenes) -> np.ndarray:
        with torch.no_grad():
            f = policy.encoder(torch.as_tensor(scenes.obs)).double().reshape(len(scenes), -1).numpy()
        return np.concatenate([f, np.ones((len(scenes), 1))], -1)

    target = fit.params["modes"].reshape(n_fit, 12)
    coef, *_ = np.linalg.lstsq(design(fit), target, rcond=None)
    err = (design(test) @ coef - test.params["modes"].reshape(n_test, 12)).reshape(n_test, 2, 6)
    return {"rotation_rms_rad": float(np.sqrt((err[..., 0:3] ** 2).mean())),
            "translation_rms": float(np.sqrt((err[..., 3:6] ** 2).mean()))}


__all__ = ["mode_probe"]
