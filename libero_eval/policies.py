"""Policies as the evaluation sees them: anything with ``predict_action_chunk(batch)``.

Baselines ``random`` and ``zero`` exercise the whole harness without a model; a policy directory is
loaded with ``VLAPolicy.from_pretrained`` (imported only then, so the harness does not depend on it).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Protocol

import numpy as np

from vla_lie_head import policy_dir

from .protocol import ACTION_DIM, OPEN_LOOP_STEPS


class ChunkPolicy(Protocol):
    """The harness's seam: ``predict_action_chunk`` on upright observations (the processor's environment
    side, ``vla_lie_head.processor``) and the gripper convention its chunks are in (``env_actions``)."""

    gripper_convention: str

    def predict_action_chunk(self, batch: dict[str, Any]) -> np.ndarray: ...


def check_gripper_convention(policy: Any, convention: str, policy_id: str) -> None:
    """Refuse a run whose gripper convention is not the one the policy declares (a silent sign flip)."""
    declared = getattr(policy, "gripper_convention", None)
    if declared is not None and declared != convention:
        raise ValueError(f"policy {policy_id}: outputs the gripper in the {declared!r} convention, but this run "
                         f"uses {convention!r} (--gripper-convention {declared})")


class RandomPolicy:
    """Uniform actions in [-1, 1]; each sample's draw comes from its own ``noise_seed``."""

    gripper_convention = "libero"

    def predict_action_chunk(self, batch: dict[str, Any]) -> np.ndarray:
        seeds = batch.get("noise_seed") or [None] * len(batch["instruction"])
        return np.stack(
            [np.random.default_rng(s).uniform(-1.0, 1.0, size=(OPEN_LOOP_STEPS, ACTION_DIM)) for s in seeds]
        ).astype(np.float32)


class ZeroPolicy:
    """Holds still with the gripper open (-1)."""

    gripper_convention = "libero"

    def predict_action_chunk(self, batch: dict[str, Any]) -> np.ndarray:
        out = np.zeros((len(batch["instruction"]), OPEN_LOOP_STEPS, ACTION_DIM), dtype=np.float32)
        out[..., -1] = -1.0
        return out


BASELINES: dict[str, Callable[[], ChunkPolicy]] = {"random": RandomPolicy, "zero": ZeroPolicy}


@dataclass
class LoadedPolicy:
    policy: ChunkPolicy
    policy_id: str
    group: str
    training_seed: int | None
    source: str


def check_policy_dir(path: Path) -> dict[str, Any]:
    """A clear error for a missing directory or file before any model code runs; returns config.json."""
    if not path.is_dir():
        raise FileNotFoundError(
            f"--policy {path}: not a directory and not a baseline (baselines: {sorted(BASELINES)}, or 'scripted')"
        )
    return policy_dir.check_policy_dir(path)


def load_policy(
    spec: str,
    device: str = "cpu",
    name: str | None = None,
    group: str | None = None,
    training_seed: int | None = None,
) -> LoadedPolicy:
    """``random`` | ``zero`` | ``scripted`` | ``oft:<dir>`` | ``ws://host:port`` | a policy directory -> the policy and its record labels."""
    if spec.startswith(("ws://", "wss://")):  # a policy server (libero_eval.remote): the labels are the server's
        from .remote.client import connect_remote_policy

        remote, labels = connect_remote_policy(spec)
        pid = name or labels.get("policy_id") or spec
        seed = training_seed if training_seed is not None else labels.get("training_seed")
        return LoadedPolicy(remote, pid, group or labels.get("group") or pid, seed, spec)
    if spec in BASELINES:
        return LoadedPolicy(BASELINES[spec](), name or spec, group or name or spec, training_seed, spec)
    if spec.startswith("oft:"):  # an OpenVLA-OFT checkpoint directory (libero_eval/oft_policy.py)
        from .oft_policy import load_oft_policy_spec

        policy, labels = load_oft_policy_spec(spec, device)
        return LoadedPolicy(policy, name or labels["policy_id"], group or labels["group"], training_seed, spec)
    if spec == "scripted":  # privileged-state expert (libero_eval/scripted): the harness's reference check
        from .scripted import ScriptedPolicy

        return LoadedPolicy(ScriptedPolicy(), name or spec, group or name or spec, training_seed, spec)
    path = Path(spec)
    meta = check_policy_dir(path)
    from vla_lie_head.policy import VLAPolicy

    try:
        policy = VLAPolicy.from_pretrained(path, map_location=device)
    except (FileNotFoundError, KeyError, ValueError, TypeError):
        raise
    except Exception as err:  # a truncated or corrupt weights file (safetensors' own error type), ...
        first = str(err).splitlines()[0][:300] if str(err) else ""
        raise ValueError(f"policy directory {path}: cannot be loaded ({type(err).__name__}: {first}); "
                         "is a file truncated? export it again") from None
    if training_seed is None:
        training_seed = policy_dir.training_seed(meta)
    # finetune.py writes <run_dir>/policy/: the run directory's name (e.g. lie-seed7) is the useful id
    resolved = path.resolve()
    policy_id = name or (resolved.parent.name if resolved.name == "policy" else resolved.name)
    return LoadedPolicy(policy, policy_id, group or policy_dir.head_name(meta) or policy_id, training_seed, str(path))
