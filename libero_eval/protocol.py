"""OpenVLA-OFT's LIBERO evaluation protocol: constants, seeds, observation and action conversion.

Facts checked against OFT's ``experiments/robot/libero/run_libero_eval.py`` and ``libero_utils.py``:
256 px cameras, 10 wait steps with the no-op ``[0, 0, 0, 0, 0, 0, -1]`` that do not count against the
suite's step limit, the chunk of 8 executed open loop, success = the environment's ``done``, images
turned 180 degrees (``[::-1, ::-1]``), proprio = eef pos + robosuite's ``quat2axisangle`` of the eef
quaternion + gripper qpos, the gripper binarized (``sign``). OFT calls ``env.seed(0)`` once per task;
here the seed is derived per episode (below), which makes an episode independent of what ran before.

The conversions themselves (the flip, the proprio layout, the gripper conventions ``libero`` and
``oft``) are the processor's environment side, :mod:`vla_lie_head.processor`, shared with training.
"""

from __future__ import annotations

import hashlib
import json
from typing import Any

import numpy as np

from vla_lie_head.contract import ACTION_DIM, DEFAULT_SHAPES
from vla_lie_head.contract import NOISE_SEEDINGS  # noqa: F401  (re-exported; owned there, torch-free)
from vla_lie_head.processor import (  # noqa: F401  (re-exported: the harness's names for the processor's)
    CAMERA_KEYS,
    GRIPPER_CONVENTIONS,
    PROPRIO_ROTATIONS,
    eef_axis_angle,
    env_actions,
    observation_to_model_input,
)

PROTOCOL_VERSION = "oft-libero-1"
ENV_RESOLUTION = 256
NUM_WAIT_STEPS = 10
OPEN_LOOP_STEPS = DEFAULT_SHAPES.chunk_size  # OFT executes its whole chunk of 8 open loop
DUMMY_ACTION = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0])


def derive_seed(*parts: Any) -> int:
    """A stable 31-bit seed from any JSON-able parts (same parts -> same seed, on every machine)."""
    digest = hashlib.sha256(json.dumps(parts, separators=(",", ":")).encode()).digest()
    return int.from_bytes(digest[:8], "little") % (2**31 - 1)


def env_seed(eval_seed: int, suite: str, task_id: int, trial: int) -> int:
    """The seed given to ``env.seed`` before an episode's reset; independent of the policy so that
    two policies are compared on the same episodes."""
    return derive_seed("env", int(eval_seed), suite, int(task_id), int(trial))


def chunk_noise_seed(eval_seed: int, suite: str, task_id: int, trial: int, chunk_index: int) -> int:
    """The policy's sampler seed for one chunk of one episode."""
    return derive_seed("noise", int(eval_seed), suite, int(task_id), int(trial), int(chunk_index))


# The harness's names for the processor's environment side (vla_lie_head.processor), kept for its callers.
observation_to_policy_input = observation_to_model_input
postprocess_actions = env_actions


def validate_chunk(chunk: Any, batch_size: int) -> np.ndarray:
    """The policy's answer must be finite (B, >=1, 7); say what came back otherwise."""
    arr = np.asarray(chunk, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[0] != batch_size or arr.shape[2] != ACTION_DIM or arr.shape[1] < 1:
        raise ValueError(f"predict_action_chunk: expected shape ({batch_size}, H, {ACTION_DIM}), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError("predict_action_chunk returned non-finite actions")
    return arr
