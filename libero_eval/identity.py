"""What makes two episode records the same experiment: the policy's fingerprint and the protocol settings.

The resume key (policy id, eval seed, suite, task, trial) names an episode; it does not say which weights
or which settings produced it. Every record therefore carries the fields of ``IDENTITY_FIELDS``, and a job
whose settings disagree with the records already in its output is refused (resuming would mix two
experiments under one id), as is a report whose inputs hold one policy id with two identities.

A fingerprint is a SHA-256 over a policy directory's files (relative names, sizes, contents). Files over
``SAMPLED_ABOVE`` bytes (a 7B backbone) are hashed by their size and three 4 MiB windows (start, middle,
end): retraining changes every window of a safetensors file, and hashing 15 GB on each start would cost
minutes.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any, Iterable

HARNESS_VERSION = 2  # bump when the harness changes what an episode does (old records are then refused)
# fields every record carries whose values must agree for records of one policy id
IDENTITY_FIELDS = ("policy_fingerprint", "harness_version", "protocol", "gripper_convention", "proprio_rotation",
                   "policy_batching", "resolution", "noise_seeding")
# identity fields added after records were first written: what a record without one was made with
LEGACY_VALUES = {"noise_seeding": "chunk"}
PER_SUITE_FIELDS = ("max_steps",)  # agree per (policy id, suite)
SAMPLED_ABOVE = 64 * 2**20
_WINDOW = 4 * 2**20


def _hash_file(h: Any, path: Path) -> None:
    size = path.stat().st_size
    h.update(f"{size}\n".encode())
    with path.open("rb") as fh:
        if size <= SAMPLED_ABOVE:
            for block in iter(lambda: fh.read(2**20), b""):
                h.update(block)
            return
        for start in (0, size // 2, size - _WINDOW):
            fh.seek(start)
            h.update(fh.read(_WINDOW))


def fingerprint_directory(directory: str | Path) -> str:
    """``sha256:<hex>`` over every file under ``directory`` (sorted relative paths, sizes, contents)."""
    root = Path(directory)
    h = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        rel = path.relative_to(root).as_posix()
        if rel.startswith(".") or "/." in rel:  # hidden files (locks, editor state) are not the policy
            continue
        h.update(rel.encode() + b"\n")
        _hash_file(h, path)
    return "sha256:" + h.hexdigest()[:32]


def fingerprint_text(*parts: str) -> str:
    """A fingerprint of something that is not a directory (a baseline's name, a module's source)."""
    return "sha256:" + hashlib.sha256("\n".join(parts).encode()).hexdigest()[:32]


def fingerprint_sources(package_dir: str | Path, label: str) -> str:
    """A code-only policy (the scripted expert): its behaviour is its source files."""
    h = hashlib.sha256(label.encode())
    for path in sorted(Path(package_dir).rglob("*.py")):
        h.update(path.name.encode() + b"\n" + path.read_bytes())
    return "sha256:" + h.hexdigest()[:32]


def job_identity(fingerprint: str, options: Any) -> dict[str, Any]:
    """The identity fields (``IDENTITY_FIELDS``) of the records a job writes for one policy."""
    from .protocol import PROTOCOL_VERSION

    return {"policy_fingerprint": fingerprint, "harness_version": HARNESS_VERSION, "protocol": PROTOCOL_VERSION,
            "gripper_convention": options.gripper_convention, "proprio_rotation": options.proprio_rotation,
            "policy_batching": options.policy_batching, "resolution": options.resolution,
            "noise_seeding": getattr(options, "noise_seeding", "chunk")}


def check_resume(path: str | Path, policy_id: str, records: Iterable[dict[str, Any]], identity: dict[str, Any],
                 max_steps: dict[str, int]) -> None:
    """Refuse to resume ``policy_id`` into ``path`` if its records were made with other settings.

    ``max_steps``: the job's step limit per suite (records of other suites are only checked for identity).
    """
    for rec in records:
        if rec.get("policy_id") != policy_id:
            continue
        expected = dict(identity)
        if rec.get("suite") in max_steps:
            expected["max_steps"] = max_steps[rec["suite"]]
        for key, new in expected.items():
            old = rec.get(key, LEGACY_VALUES.get(key))
            if old != new:
                why = " (recorded by an older harness)" if key not in rec else ""
                raise ValueError(
                    f"{path}: policy {policy_id}'s records were made with {key}={old!r}{why}, this job has {new!r}; "
                    f"they are not the same experiment: start fresh with another --out (or move {path} away)")


def check_consistent(records: Iterable[tuple[str, dict[str, Any]]]) -> None:
    """Refuse records (``(source, record)`` pairs) where one policy id has two identities: a report would
    pool two different experiments under one name."""
    seen: dict[tuple, tuple[Any, str]] = {}
    for source, rec in records:
        pid = rec.get("policy_id")
        items = [((pid, key), key) for key in IDENTITY_FIELDS]
        items += [((pid, rec.get("suite"), key), key) for key in PER_SUITE_FIELDS]
        for slot, key in items:
            value = rec.get(key, LEGACY_VALUES.get(key))
            if slot not in seen:
                seen[slot] = (value, source)
            elif seen[slot][0] != value:
                old, where = seen[slot]
                raise ValueError(
                    f"policy id {pid!r}: records disagree on {key} ({old!r} in {where}, {value!r} in {source}); "
                    f"they are different experiments: give one of them another policy id (--name) or report them apart")


def check_unique_ids(labelled: Iterable[tuple[str, str]]) -> None:
    """Refuse a job in which two policies (``(policy id, source)`` pairs) share an id."""
    first: dict[str, str] = {}
    for pid, source in labelled:
        if pid in first:
            raise ValueError(f"policies {first[pid]!r} and {source!r} both have the policy id {pid!r}: the second "
                             "would be skipped as already recorded; give each a distinct name (policies[i].name)")
        first[pid] = source
