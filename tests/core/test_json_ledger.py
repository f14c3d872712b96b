"""``update_json_file``: the one locked read-modify-write behind the closed loop's ledgers and the regenerated
suite's metainfo. Processes updating one ledger side by side keep each other's entries; bad JSON is named."""

from __future__ import annotations

import json
import multiprocessing as mp
from pathlib import Path

import pytest

from vla_lie_head.experiment.training_curves import read_ledger, write_entry
from vla_lie_head.utils.atomic import update_json_file


def _add_entries(path: str, worker: int, count: int) -> None:
    for i in range(count):
        update_json_file(path, lambda d, k=f"w{worker}-{i}": {**d, k: {"worker": worker, "i": i}}, "test ledger")


def test_processes_side_by_side_keep_every_entry(tmp_path: Path) -> None:
    path = tmp_path / "ledger.json"
    ctx = mp.get_context("fork")
    procs = [ctx.Process(target=_add_entries, args=(str(path), w, 40)) for w in range(4)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(60)
        assert p.exitcode == 0
    data = json.loads(path.read_text())
    assert sorted(data) == sorted(f"w{w}-{i}" for w in range(4) for i in range(40))  # nothing written over
    assert [p.name for p in tmp_path.iterdir() if p.suffix == ".tmp"] == []  # no temporary file left behind


def test_a_failing_update_keeps_the_old_file(tmp_path: Path) -> None:
    path = tmp_path / "ledger.json"
    update_json_file(path, lambda d: {"a": 1}, "test ledger")

    def boom(d: dict) -> dict:
        raise RuntimeError("mid-update")

    with pytest.raises(RuntimeError, match="mid-update"):
        update_json_file(path, boom, "test ledger")
    assert json.loads(path.read_text()) == {"a": 1}


def test_bad_json_names_the_file_and_its_role(tmp_path: Path) -> None:
    path = tmp_path / "validation_curves.json"
    path.write_text("{not json")
    with pytest.raises(ValueError, match=r"validation_curves\.json: not valid JSON .*validation-curve ledger"):
        write_entry(path, "t0-l1-seed0", {"step": [1], "val/action_l1": [0.5]})
    path.write_text("[1, 2]")
    with pytest.raises(ValueError, match="expected a JSON object, got list"):
        update_json_file(path, lambda d: d, "test ledger")


def test_the_curve_ledger_round_trips(tmp_path: Path) -> None:
    path = tmp_path / "validation_curves.json"
    write_entry(path, "t1-lie-seed0", {"step": [400, 800], "val/action_l1": [0.7, 0.3]})
    write_entry(path, "t1-l1-seed0", {"step": [400], "val/action_l1": [0.4]})
    assert read_ledger(path) == {"t1-lie-seed0": {"step": [400, 800], "val/action_l1": [0.7, 0.3]},
                                 "t1-l1-seed0": {"step": [400], "val/action_l1": [0.4]}}
