"""The runner's calls into the policy: one per waiting sample (batch-invariant) or one for all of them.

Each answer is validated on its own, so that one bad sample (a NaN, a wrong shape) is recorded as a
crash of its episode and does not crash the other episodes of the batch.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from .env import ObsRequest
from .protocol import validate_chunk

log = logging.getLogger("libero_eval.runner")
POLICY_BATCHING = ("per_sample", "batched")


def share_cores_with_workers(workers: int) -> None:
    """Leave the simulator workers their cores: cap this process's torch intra-op threads.

    A CPU policy whose thread pool competes with the workers for the same cores stalls on every
    synchronisation (10x slower steps were measured on 2 cores); a GPU policy does not care.
    """
    import torch  # the harness's baselines do not need it; a torch policy has imported it already

    from .cpu_share import usable_cores

    free = max(1, usable_cores() - workers)
    if torch.get_num_threads() > free:
        torch.set_num_threads(free)


def predict_chunks(policy: Any, requests: list[ObsRequest], batching: str = "per_sample"
                   ) -> list[tuple[np.ndarray | None, str | None]]:
    """One ``(chunk, None)`` or ``(None, error)`` per request, each answer validated on its own.

    ``per_sample``: one call per request (batch-invariant); ``batched``: one call for all of them.
    """
    if batching not in POLICY_BATCHING:
        raise ValueError(f"policy_batching {batching!r}: expected one of {POLICY_BATCHING}")
    if batching == "per_sample":
        return [answer for r in requests for answer in _call_policy(policy, [r])]
    return _call_policy(policy, requests)


def _call_policy(policy: Any, group: list[ObsRequest]) -> list[tuple[np.ndarray | None, str | None]]:
    batch = {
        "images": np.stack([r.images for r in group]),
        "proprio": np.stack([r.proprio for r in group]),
        "instruction": [r.instruction for r in group],
        "noise_seed": [int(r.noise_seed) for r in group],
    }
    if any(r.privileged is not None for r in group):  # privileged-state policies (libero_eval/scripted)
        batch["privileged"] = [r.privileged for r in group]
    try:
        raw = np.asarray(policy.predict_action_chunk(batch), dtype=np.float64)
        if raw.ndim != 3 or raw.shape[0] != len(group):
            validate_chunk(raw, len(group))  # raises, naming the shape that came back
    except Exception as err:  # the policy crashed: a crash, not a failure
        error = f"policy error: {type(err).__name__}: {err}"
        log.error("%s on a batch of %d", error, len(group))
        return [(None, error)] * len(group)
    out: list[tuple[np.ndarray | None, str | None]] = []
    for row in raw:
        try:
            out.append((validate_chunk(row[None], 1)[0], None))
        except ValueError as err:
            out.append((None, f"policy error: {err}"))
    return out
