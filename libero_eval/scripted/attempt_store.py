"""Finished recording attempts on disk, one file pair each, so a recording that crashed resumes.

A recording of 50 demos per task runs for an hour; a worker killed for memory, a reboot or Ctrl-C must
not cost the attempts already finished. Each attempt is written (atomically) when it finishes:
``attempt_<k>.json`` (its summary; written last, so its presence means the attempt is complete) and, for a
success, ``attempt_<k>.npz`` (its arrays). ``identity.json`` names what the attempts were made with; a
store made with anything else is refused rather than mixed in.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from .rollout import Attempt

ARRAY_FIELDS = ("actions", "ee_states", "gripper_states", "joint_states", "states", "robot_states")


def _write_atomic(path: Path, write: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        write(f)
    os.replace(tmp, path)


class AttemptStore:
    """The finished attempts of one task's recording, in ``root``."""

    def __init__(self, root: str | Path, identity: dict[str, Any]):
        self.root = Path(root)
        self.identity = identity

    def open(self) -> dict[int, Attempt]:
        """Create the store or check an existing one's identity; returns the attempts finished so far."""
        self.root.mkdir(parents=True, exist_ok=True)
        ident = self.root / "identity.json"
        if ident.exists():
            old = json.loads(ident.read_text())
            for key in sorted(set(old) | set(self.identity)):
                if old.get(key) != self.identity.get(key):
                    raise ValueError(f"{ident}: key {key!r} is {old.get(key)!r}, this recording has "
                                     f"{self.identity.get(key)!r}; its attempts cannot be resumed (remove {self.root})")
        else:
            _write_atomic(ident, lambda f: f.write(json.dumps(self.identity, sort_keys=True, indent=1).encode()))
        return {a.index: a for a in (self._load(p) for p in sorted(self.root.glob("attempt_*.json")))}

    def save(self, attempt: Attempt) -> None:
        stem = self.root / f"attempt_{attempt.index:05d}"
        if attempt.arrays is not None:
            arrays = {k: getattr(attempt.arrays, k) for k in ARRAY_FIELDS}
            arrays["model_file"] = np.array(attempt.arrays.model_file)
            if attempt.arrays.expert_actions is not None:  # DART's / a takeover's labels (a resume must keep them)
                arrays["expert_actions"] = attempt.arrays.expert_actions
            _write_atomic(stem.with_suffix(".npz"), lambda f: np.savez(f, **arrays))
        _write_atomic(stem.with_suffix(".json"), lambda f: f.write(json.dumps(attempt.summary()).encode()))

    def _load(self, path: Path) -> Attempt:
        from vla_lie_head.data.writer import DemoArrays

        s = json.loads(path.read_text())
        attempt = Attempt(s["attempt"], s["seed"], s["success"], s["steps"], s["choices"], s["seconds"])
        if attempt.success:
            npz = path.with_suffix(".npz")
            if not npz.exists():
                raise FileNotFoundError(f"{npz}: missing, but {path.name} records a success")
            with np.load(npz) as z:
                attempt.arrays = DemoArrays(agentview_rgb=None, eye_in_hand_rgb=None, model_file=str(z["model_file"]),
                                            expert_actions=z["expert_actions"] if "expert_actions" in z else None,
                                            **{k: z[k] for k in ARRAY_FIELDS})
        return attempt

    def remove(self) -> None:
        shutil.rmtree(self.root, ignore_errors=True)
