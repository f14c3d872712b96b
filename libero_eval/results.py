"""Durable episode records: one JSON line per finished episode, appended, flushed and fsync'ed.

A crash can leave at most one truncated last line; opening the file for appending repairs it (the
partial line is cut off, with a logged message) and never touches a complete record. Reading
without repairing skips such a line with a warning. A bad line that is *not* the last one is an
error: that is not a crash artefact and silently dropping it would bias the results.
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

log = logging.getLogger(__name__)

KEY_FIELDS = ("policy_id", "eval_seed", "suite", "task_id", "trial")
OUTCOME_FIELDS = ("success", "steps", "actions_sha")


_NUMBER = (int, float)
# field -> (accepted types, whether null is allowed, what the error says is expected); checked on every read
FIELD_TYPES: dict[str, tuple[tuple[type, ...], bool, str]] = {
    "policy_id": ((str,), False, "a string"),
    "eval_seed": ((int,), False, "an integer"),
    "suite": ((str,), False, "a string"),
    "task_id": ((int,), False, "an integer"),
    "trial": ((int,), False, "an integer"),
    "success": ((bool,), True, "true, false or null"),
    "error": ((str,), True, "a string or null"),
    "steps": ((int,), True, "an integer or null"),
    "seconds": (_NUMBER, True, "a number or null"),
    "group": ((str,), True, "a string or null"),
    "training_seed": ((int,), True, "an integer or null"),
    "max_steps": ((int,), True, "an integer or null"),
    "retries": ((int,), True, "an integer or null"),
    "task_name": ((str,), True, "a string or null"),
    "actions_sha": ((str,), True, "a string or null"),
    "state_sha": ((str,), True, "a string or null"),
    "policy_fingerprint": ((str,), True, "a string or null"),
    "goals": ((dict,), True, "an object (goal predicate -> true/false) or null"),
}


def record_problem(rec: dict[str, Any]) -> str | None:
    """What is wrong with a record's fields (``None``: nothing): a missing key field, a value of the wrong
    type (``"yes"`` is not a success; ``true`` is not an integer), or a finished episode without an outcome."""
    for name in KEY_FIELDS:
        if name not in rec:
            return f"field {name!r} is missing (a record needs {list(KEY_FIELDS)})"
    for name, (types, nullable, expected) in FIELD_TYPES.items():
        if name not in rec:
            continue
        value = rec[name]
        if value is None and nullable:
            continue
        wrong_bool = isinstance(value, bool) and bool not in types
        if wrong_bool or not isinstance(value, types):
            return f"field {name!r} is {json.dumps(value)} (expected {expected})"
    if rec.get("error") is None and not isinstance(rec.get("success"), bool):
        return f"field 'success' is {json.dumps(rec.get('success'))} in a record without an error (expected true or false)"
    return None


def record_key(rec: dict[str, Any]) -> tuple:
    try:
        return tuple(rec[k] for k in KEY_FIELDS)
    except KeyError as err:
        raise KeyError(f"episode record lacks field {err.args[0]!r} (needs {KEY_FIELDS})") from None


CRASH_MODES = ("failure", "exclude")  # an episode that raised: OFT's failure (default), or left out of rates
COUNTED_AS_FAILURE = "crash_counted_as_failure"  # set on a crash's scoring copy (never written to a file)


def is_crash(rec: dict[str, Any]) -> bool:
    """Whether the record is a crash left out of rates (a crash scored as a failure is not)."""
    return rec.get("error") is not None


def crashed(rec: dict[str, Any]) -> bool:
    """Whether the episode crashed, however it is scored: what every crash count shows."""
    return is_crash(rec) or bool(rec.get(COUNTED_AS_FAILURE))


def scored(records: Iterable[dict[str, Any]], crashes: str = "failure") -> list[dict[str, Any]]:
    """The records as rates count them: ``failure`` (OpenVLA-OFT's rule: an episode that raises is a failed
    trial) turns each crash into a failure marked ``COUNTED_AS_FAILURE``; ``exclude`` leaves crashes out."""
    if crashes not in CRASH_MODES:
        raise ValueError(f"crashes {crashes!r}: expected one of {CRASH_MODES}")
    if crashes == "exclude":
        return list(records)
    return [{**r, "success": False, "error": None, COUNTED_AS_FAILURE: True} if is_crash(r) else r for r in records]


def _parse_lines(path: Path, data: bytes) -> tuple[list[dict[str, Any]], int | None]:
    """Records, and where a partial last line starts (``-1``: complete but missing its newline)."""
    lines = data.split(b"\n")
    tail = lines.pop()  # b"" when the file ends with a newline
    records: list[dict[str, Any]] = []
    offset = 0
    for i, raw in enumerate(lines):
        if raw.strip():
            rec = _parse_one(raw)
            if rec is None:
                raise ValueError(f"{path}:{i + 1}: not a JSON episode record; fix or remove that line")
            records.append(_checked(path, i + 1, rec))
        offset += len(raw) + 1
    if not tail.strip():
        return records, None
    rec = _parse_one(tail)
    if rec is None:
        return records, offset
    records.append(_checked(path, len(lines) + 1, rec))
    return records, -1


def _checked(path: Path, line: int, rec: dict[str, Any]) -> dict[str, Any]:
    problem = record_problem(rec)
    if problem is not None:
        raise ValueError(f"{path}:{line}: {problem}")
    return rec


def _parse_one(raw: bytes) -> dict[str, Any] | None:
    try:
        rec = json.loads(raw)
    except ValueError:
        return None
    return rec if isinstance(rec, dict) else None


def read_records(path: str | Path, repair: bool = False) -> list[dict[str, Any]]:
    """All complete records of an episode file (missing file: none). ``repair`` fixes a truncated tail."""
    path = Path(path)
    if not path.exists():
        return []
    data = path.read_bytes()
    records, cut = _parse_lines(path, data)
    if cut is None:
        return records
    if cut == -1:  # last record complete, newline missing
        if repair:
            with path.open("ab") as fh:
                fh.write(b"\n")
                fh.flush()
                os.fsync(fh.fileno())
            log.warning("%s: added the missing newline after the last record", path)
        return records
    dropped = len(data) - cut
    if repair:
        with path.open("r+b") as fh:
            fh.truncate(cut)
            fh.flush()
            os.fsync(fh.fileno())
        log.warning("%s: removed a truncated last line (%d bytes, from an interrupted run); %d complete records kept",
                    path, dropped, len(records))
    else:
        log.warning("%s: ignoring a truncated last line (%d bytes)", path, dropped)
    return records


def latest_by_key(records: Iterable[dict[str, Any]]) -> dict[tuple, dict[str, Any]]:
    """One record per episode: a completed record beats a crash; among equals the later one wins."""
    out: dict[tuple, dict[str, Any]] = {}
    for rec in records:
        key = record_key(rec)
        old = out.get(key)
        if old is None or is_crash(old) or not is_crash(rec):
            if old is not None and not is_crash(old) and not is_crash(rec):
                continue  # keep the first completed record; a duplicate never replaces it
            out[key] = rec
    return out


class EpisodeWriter:
    """Appends records to one file, each flushed and fsync'ed before ``append`` returns."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.existing = read_records(self.path, repair=True)
        self._fh = self.path.open("a", encoding="utf-8")

    def append(self, rec: dict[str, Any]) -> None:
        self._fh.write(json.dumps(rec, sort_keys=True) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()

    def __enter__(self) -> "EpisodeWriter":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


@dataclass
class MergeReport:
    inputs: dict[str, int] = field(default_factory=dict)  # file -> records read
    merged: int = 0
    duplicates: int = 0  # identical outcome recorded twice (dropped)
    superseded_crashes: int = 0  # a crash replaced by a completed record of the same episode
    conflicts: list[dict[str, Any]] = field(default_factory=list)  # same episode, different outcomes


def combine_records(named: list[tuple[str, list[dict[str, Any]]]]) -> tuple[dict[tuple, dict[str, Any]], MergeReport]:
    """One record per episode from several sources; duplicates dropped, conflicts reported (first kept)."""
    report = MergeReport()
    chosen: dict[tuple, dict[str, Any]] = {}
    for source, recs in named:
        report.inputs[source] = len(recs)
        for rec in recs:
            key = record_key(rec)
            old = chosen.get(key)
            if old is None:
                chosen[key] = rec
            elif is_crash(rec):
                report.duplicates += 1
            elif is_crash(old):
                chosen[key] = rec
                report.superseded_crashes += 1
            elif all(old.get(f) == rec.get(f) for f in OUTCOME_FIELDS):
                report.duplicates += 1
            else:
                report.conflicts.append(
                    {"key": dict(zip(KEY_FIELDS, key)), "kept": {f: old.get(f) for f in OUTCOME_FIELDS},
                     "other": {f: rec.get(f) for f in OUTCOME_FIELDS}, "source": source}
                )
    report.merged = len(chosen)
    return chosen, report


def merge_files(inputs: list[str | Path], output: str | Path) -> MergeReport:
    """Join shard files into ``output`` (written atomically)."""
    named = []
    for p in inputs:
        if not Path(p).is_file():
            raise FileNotFoundError(f"merge: episode file not found: {p}")
        named.append((str(p), read_records(p)))
    from .identity import check_consistent  # shards of one job agree; two experiments under one id do not

    check_consistent((source, rec) for source, recs in named for rec in recs)
    chosen, report = combine_records(named)
    out = Path(output)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    with tmp.open("w", encoding="utf-8") as fh:
        for rec in chosen.values():
            fh.write(json.dumps(rec, sort_keys=True) + "\n")
        fh.flush()
        os.fsync(fh.fileno())
    tmp.replace(out)
    return report
