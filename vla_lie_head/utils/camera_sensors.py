"""Skip a robosuite environment's camera rendering without changing its physics or its other observations.

On a CPU, rendering the two cameras is what a LIBERO step costs (about 7x the physics, whatever the
resolution: the software renderer's cost per call is mostly fixed). A caller that will not use a frame
swaps the camera *sensors* for stubs that return the last image in robosuite's observation cache; the
observables themselves stay enabled, so robosuite samples every sensor at exactly the same sub-steps and
the states, proprio and (when rendering is switched back on) frames are bit-identical to a rendered run.
One owner for the evaluation harness (``libero_eval.env.TaskEnv``) and the demo regenerator.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vla_lie_head.processor import CAMERA_KEYS


class StaleImage:
    """A camera sensor stub: the last rendered image from robosuite's observation cache, no rendering."""

    def __init__(self, name: str, real: Any):
        self.name, self.real = name, real
        self.__modality__ = getattr(real, "__modality__", "image")

    def __call__(self, obs_cache: dict[str, Any]) -> np.ndarray:
        if self.name in obs_cache:
            return obs_cache[self.name]
        return self.real(obs_cache)


def set_camera_rendering(robosuite_env: Any, on: bool) -> bool:
    """Render ``robosuite_env``'s two cameras on the next steps (``True``) or skip it (``False``).

    ``robosuite_env`` is the robosuite environment (LIBERO's ``OffScreenRenderEnv(...).env``). Returns
    whether skipping works (False: an environment without those camera observables; nothing changed).
    """
    observables = getattr(robosuite_env, "_observables", None)
    if not isinstance(observables, dict) or not all(k in observables for k in CAMERA_KEYS):
        return False
    if not all(hasattr(observables[k], "_sensor") for k in CAMERA_KEYS):
        return False
    for name in CAMERA_KEYS:
        obs = observables[name]
        current = obs._sensor
        real = current.real if isinstance(current, StaleImage) else current
        obs._sensor = real if on else StaleImage(name, real)
    return True
