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

from .identity import fingerprint_directory, fingerprint_sources, fingerprint_text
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
    fingerprint: str | None = None  # of the weights and config (libero_eval.identity); None: unknown


def directory_policy_id(path: str | Path) -> str:
    """The id of a policy directory's records: finetune.py writes ``<run_dir>/policy`` (id: the run's name,
    e.g. ``lie-seed7``) and ``--export`` writes ``<run_dir>/policy-step_XXXXXXXX`` (id: ``lie-seed7-step_XXXXXXXX``,
    so exports of two runs never share an id); any other directory is named by itself."""
    resolved = Path(path).resolve()
    if resolved.name == "policy":
        return resolved.parent.name
    if resolved.name.startswith("policy-"):
        return f"{resolved.parent.name}-{resolved.name[len('policy-'):]}"
    return resolved.name


def local_identity(spec: str, name: str | None = None) -> tuple[str, str] | None:
    """(policy id, fingerprint) of a policy that is not served remotely, without loading a model
    (so a job can refuse duplicate ids and mismatched records before anything runs); None for ``ws://``."""
    if spec.startswith(("ws://", "wss://")):
        return None
    if spec in BASELINES:
        return name or spec, fingerprint_text("baseline", spec)
    if spec == "scripted":
        return name or spec, fingerprint_sources(Path(__file__).parent / "scripted", "scripted")
    if spec.startswith("oft:"):
        path, _, key = spec[len("oft:"):].partition("@")
        if not Path(path).is_dir():
            raise FileNotFoundError(f"--policy {spec}: {path} is not a directory")
        return name or Path(path).resolve().name, fingerprint_text(fingerprint_directory(path), "unnorm_key", key)
    check_policy_dir(Path(spec))
    return name or directory_policy_id(spec), fingerprint_directory(spec)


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
        fingerprint = labels.get("fingerprint") or fingerprint_text("remote, no fingerprint announced", spec)
        return LoadedPolicy(remote, pid, group or labels.get("group") or pid, seed, spec, fingerprint)
    policy_id, fingerprint = local_identity(spec, name)  # type: ignore[misc]
    if spec in BASELINES:
        return LoadedPolicy(BASELINES[spec](), policy_id, group or policy_id, training_seed, spec, fingerprint)
    if spec.startswith("oft:"):  # an OpenVLA-OFT checkpoint directory (libero_eval/oft_policy.py)
        from .oft_policy import load_oft_policy_spec

        policy, labels = load_oft_policy_spec(spec, device)
        return LoadedPolicy(policy, policy_id, group or labels["group"], training_seed, spec, fingerprint)
    if spec == "scripted":  # privileged-state expert (libero_eval/scripted): the harness's reference check
        from .scripted import ScriptedPolicy

        return LoadedPolicy(ScriptedPolicy(), policy_id, group or policy_id, training_seed, spec, fingerprint)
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
    return LoadedPolicy(policy, policy_id, group or policy_dir.head_name(meta) or policy_id, training_seed, str(path),
                        fingerprint)
