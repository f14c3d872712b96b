"""What travels over the wire: observation keys and conventions, the metadata, request checking.

Keys follow openpi's LIBERO example (``observation/image``, ``observation/wrist_image``,
``observation/state``, ``prompt``), so a client written for openpi's LIBERO server only changes its
address. The conventions are the harness's (``libero_eval.protocol``): images upright (LIBERO's
frames turned 180 degrees) unless the request says ``image_orientation: "libero_raw"``; the 8-dim
state as in training; actions raw LIBERO OSC_POSE deltas. Everything is checked here, before a
request can join a batch, so one client's bad message never fails another client's batch.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..protocol import ACTION_DIM, CAMERA_KEYS, PROTOCOL_VERSION

IMAGE_KEY, WRIST_KEY, STATE_KEY, PROMPT_KEY = "observation/image", "observation/wrist_image", "observation/state", "prompt"
SEED_KEY, ORIENTATION_KEY, ACTIONS_KEY = "noise_seed", "image_orientation", "actions"
ORIENTATIONS = ("upright", "libero_raw")
STATE_DIM = 8
MAX_IMAGE_SIDE = 2048
MAX_SEED = 2**63 - 1
WIRE_FORMAT = "openpi-websocket-msgpack-numpy"

OBSERVATION_DOC = {
    IMAGE_KEY: f"uint8 (H, W, 3) RGB third-person camera ({CAMERA_KEYS[0]}), upright: LIBERO's frame turned 180 "
               "degrees, obs['agentview_image'][::-1, ::-1]; any H, W (the policy crops and resizes as in training)",
    WRIST_KEY: f"uint8 (H, W, 3) RGB wrist camera ({CAMERA_KEYS[1]}), upright like {IMAGE_KEY}, same H, W",
    STATE_KEY: "float32/float64 (8,) finite: eef position (3, m) + eef axis-angle (3, rad; robosuite's "
               "quat2axisangle of robot0_eef_quat, angle in [0, 2 pi]) + gripper qpos (2)",
    PROMPT_KEY: "str, the task instruction (LIBERO's task.language)",
    SEED_KEY: "optional int in [0, 2**63): the sampler's noise seed (same seed and inputs -> same chunk, as "
              "'determinism' states); drawn by the server when absent and echoed in the reply",
    ORIENTATION_KEY: "optional 'upright' (default) or 'libero_raw' (frames as LIBERO renders them; the server "
                     "turns them upright)",
}


class RequestError(ValueError):
    """A request the server refuses; the text names the key and what was expected."""


@dataclass
class Item:
    """One observation, checked and in the policy's form. The images are views of the received
    message (turned upright by striding, not copied): the batcher copies them once, into the batch."""

    image: np.ndarray  # uint8 (H, W, 3) upright third-person camera
    wrist: np.ndarray  # uint8 (H, W, 3) upright wrist camera
    proprio: np.ndarray  # float32 (8,)
    instruction: str
    noise_seed: int

    @property
    def group_key(self) -> tuple:
        """Items batch together only when their images stack: the shape of their (2, H, W, 3) pair."""
        return (2, *self.image.shape)


def determinism(batching: str) -> str:
    """What 'same seed and inputs -> same chunk' means under the server's batching."""
    if batching == "per_sample":
        return ("per_sample: one model call per observation, so the same seed and inputs give a bit-identical "
                "chunk whatever other requests arrive at the same time")
    return ("batched: observations that arrive together share one model call; the same seed and inputs give the "
            "same chunk up to float rounding that depends on the batch (measured on tiny CPU policies: up to "
            "1.3e-6; larger models and GPU kernels may differ more), so episodes may not reproduce bit for bit; "
            "serve with --batching per_sample for bit-identical chunks")


def metadata(labels: dict[str, Any], chunk_size: int, limits: dict[str, Any], token_required: bool) -> dict[str, Any]:
    """Sent on connect (openpi's protocol): who the policy is and how to talk to it."""
    return {
        "server": "vla-lie-head",
        "wire_format": WIRE_FORMAT,
        "eval_protocol": PROTOCOL_VERSION,
        "policy": labels,
        "observation": OBSERVATION_DOC,
        "batched_request": f"optional: {PROMPT_KEY} a list of B strings, every array with a leading B axis, "
                           f"{SEED_KEY} a list of B ints; the reply's {ACTIONS_KEY} is then (B, chunk, 7)",
        "action": {
            "key": ACTIONS_KEY, "shape": [chunk_size, ACTION_DIM], "dtype": "float32",
            "layout": "[dx, dy, dz, drx, dry, drz, gripper]: raw LIBERO OSC_POSE deltas in [-1, 1], executed "
                      "open loop", "gripper": labels.get("gripper_doc", ""),
        },
        "reply": {ACTIONS_KEY: "float32 (chunk, 7)", SEED_KEY: "int, the seed used",
                  "server_timing": "{infer_ms, queue_ms, batch_size}"},
        "errors": "a text frame 'error: ...' answers a refused request; the connection stays open",
        "limits": limits,
        "determinism": determinism(limits.get("batching", "per_sample")),
        "auth": "header 'Authorization: Api-Key <token>' (openpi_client's api_key)" if token_required else "none",
    }


def _image(value: Any, key: str, lead: tuple[int, ...]) -> np.ndarray:
    if not isinstance(value, np.ndarray):
        raise RequestError(f"{key!r}: expected a numpy uint8 array (H, W, 3), got {type(value).__name__}")
    if value.dtype != np.uint8:
        raise RequestError(f"{key!r}: expected dtype uint8, got {value.dtype}")
    n = len(lead)
    ok = value.ndim == n + 3 and value.shape[:n] == lead and value.shape[-1] == 3
    ok = ok and all(1 <= s <= MAX_IMAGE_SIDE for s in value.shape[n:n + 2])
    if not ok:
        want = "(" + "".join(f"{b}, " for b in lead) + f"H, W, 3) with 1 <= H, W <= {MAX_IMAGE_SIDE}"
        raise RequestError(f"{key!r}: expected shape {want}, got {tuple(value.shape)}")
    return value


def _state(value: Any, lead: tuple[int, ...]) -> np.ndarray:
    if isinstance(value, (list, tuple)) and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        value = np.asarray(value, dtype=np.float64)  # a plain list of numbers (clients without numpy)
    if not isinstance(value, np.ndarray) or value.dtype.kind != "f":
        got = value.dtype if isinstance(value, np.ndarray) else type(value).__name__
        raise RequestError(f"{STATE_KEY!r}: expected a float32/float64 array {lead + (STATE_DIM,)}, got {got}")
    if value.shape != lead + (STATE_DIM,):
        raise RequestError(f"{STATE_KEY!r}: expected shape {lead + (STATE_DIM,)}, got {tuple(value.shape)}")
    if not np.isfinite(value).all():
        raise RequestError(f"{STATE_KEY!r}: contains NaN or infinity")
    return value.astype(np.float32)


def _prompts(value: Any) -> tuple[list[str], bool]:
    batched = isinstance(value, (list, tuple))
    prompts = list(value) if batched else [value]
    if not prompts or any(not isinstance(p, str) or not p.strip() for p in prompts):
        raise RequestError(f"{PROMPT_KEY!r}: expected a non-empty instruction string (or a non-empty list of them)")
    return prompts, batched


def _seeds(value: Any, n: int, batched: bool, draw) -> list[int]:
    if value is None:
        return [draw() for _ in range(n)]
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value[()]  # a 0-d array, as numpy clients may send a scalar
    seeds = list(value) if batched and isinstance(value, (list, tuple, np.ndarray)) else [value]
    if len(seeds) != n or (not batched and isinstance(value, (list, tuple, np.ndarray))):
        raise RequestError(f"{SEED_KEY!r}: expected {'a list of ' + str(n) + ' ints' if batched else 'one int'}")
    out = []
    for s in seeds:
        if isinstance(s, (bool, np.bool_)) or not isinstance(s, (int, np.integer)) or not 0 <= int(s) <= MAX_SEED:
            raise RequestError(f"{SEED_KEY!r}: expected integers in [0, 2**63), got {s!r}")
        out.append(int(s))
    return out


def parse_request(msg: Any, draw_seed) -> tuple[list[Item], bool]:
    """A decoded message -> its items and whether it was a batched request; ``RequestError`` if bad."""
    if not isinstance(msg, dict):
        raise RequestError(f"a request must be a map of observation keys, got {type(msg).__name__}")
    missing = [k for k in (IMAGE_KEY, WRIST_KEY, STATE_KEY, PROMPT_KEY) if k not in msg]
    if missing:
        raise RequestError(f"missing key(s) {missing}; a request needs {[IMAGE_KEY, WRIST_KEY, STATE_KEY, PROMPT_KEY]}")
    prompts, batched = _prompts(msg[PROMPT_KEY])
    lead = (len(prompts),) if batched else ()
    image = _image(msg[IMAGE_KEY], IMAGE_KEY, lead)
    wrist = _image(msg[WRIST_KEY], WRIST_KEY, lead)
    if image.shape != wrist.shape:
        raise RequestError(f"{IMAGE_KEY!r} {tuple(image.shape)} and {WRIST_KEY!r} {tuple(wrist.shape)}: need equal shapes")
    state = _state(msg[STATE_KEY], lead)
    orientation = msg.get(ORIENTATION_KEY, "upright")
    if orientation not in ORIENTATIONS:
        raise RequestError(f"{ORIENTATION_KEY!r}: expected one of {list(ORIENTATIONS)}, got {orientation!r}")
    seeds = _seeds(msg.get(SEED_KEY), len(prompts), batched, draw_seed)
    if orientation == "libero_raw":  # a view: the batcher's one copy turns them upright
        image, wrist = image[..., ::-1, ::-1, :], wrist[..., ::-1, ::-1, :]
    if not batched:
        return [Item(image, wrist, state, prompts[0], seeds[0])], False
    return [Item(image[i], wrist[i], state[i], prompts[i], seeds[i]) for i in range(len(prompts))], True
