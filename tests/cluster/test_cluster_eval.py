"""``vla-eval --cluster slurm`` on a real one-node Slurm: a job array of shards, each the ordinary harness.

Tiny episodes (task 0 of libero_10, a few policy steps, the ``random`` baseline, one worker per shard).
"""

from __future__ import annotations

import json
import subprocess
import threading
import time
from pathlib import Path

import pytest

pytest.importorskip("libero.libero")

from libero_eval.config import load_job_config  # noqa: E402
from libero_eval.evaluate import evaluate  # noqa: E402
from libero_eval.results import is_crash, read_records, record_key  # noqa: E402

pytestmark = pytest.mark.sim
OUTCOME = ("success", "steps", "actions_sha", "state_sha", "env_seed", "error")


def _job(out: Path, trials: int, max_steps: int, **cluster) -> object:
    over = {"policies": ["random"], "suite": "libero_10", "tasks": [0], "seeds": [0], "trials_per_task": trials,
            "max_steps": max_steps, "workers": 1, "out": str(out), "progress": False}
    if cluster:
        over["cluster"] = {"engine": "slurm", "cpus_per_task": 1, "poll_s": 1.0, "time_min": 20, **cluster}
    return load_job_config(None, over)


def _outcomes(path: Path) -> dict[tuple, tuple]:
    return {record_key(r): tuple(r.get(k) for k in OUTCOME) for r in read_records(path)}


def test_a_sharded_evaluation_records_the_same_episodes_as_a_local_run(slurm, tmp_path):
    local = evaluate(_job(tmp_path / "local", trials=3, max_steps=8))
    sharded = evaluate(_job(tmp_path / "slurm", trials=3, max_steps=8, shards=3))
    assert sharded["shards"] == 3 and sharded["missing_shards"] == []
    assert [s["state"] for s in sharded["shard_jobs"]] == ["finished"] * 3
    assert len({s["job_id"].split("_")[0] for s in sharded["shard_jobs"]}) == 1  # one array of 3 tasks
    for k in range(3):  # each array task wrote its own records
        assert len(read_records(tmp_path / "slurm" / f"episodes.shard-{k}-of-3.jsonl")) == 1
    a, b = _outcomes(Path(local["episodes_file"])), _outcomes(Path(sharded["episodes_file"]))
    assert len(a) == 3 and a == b  # the same episodes, bit for bit (actions and final state digests)
    assert all(v[-1] is None for v in a.values())
    assert (tmp_path / "slurm" / "summary.md").is_file() and (tmp_path / "slurm" / "slurm" / "shards.json").is_file()


def _wait_for(cond, timeout_s: float = 300) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.2)


def test_a_cancelled_shard_loses_only_its_episode_in_flight_and_a_rerun_completes_it(slurm, tmp_path, capsys):
    out = tmp_path / "eval"
    # submitit's jobs bypass SIGTERM, so a cancelled shard runs on until Slurm's SIGKILL, KillWait (5 s on the CI
    # cluster) later: 4 episodes per shard keep one from finishing in that grace
    cfg = _job(out, trials=8, max_steps=16, shards=2)
    first: dict = {}
    thread = threading.Thread(target=lambda: first.update(evaluate(cfg)))
    thread.start()
    shard0 = out / "episodes.shard-0-of-2.jsonl"
    _wait_for(lambda: len(read_records(shard0)) >= 1)
    job0 = json.loads((out / "slurm" / "shards.json").read_text())["jobs"]["0"]
    subprocess.run(["scancel", job0], check=True)
    thread.join(timeout=600)
    assert not thread.is_alive()
    kept = {record_key(r): r for r in read_records(shard0)}
    assert 1 <= len(kept) < 4 and not any(is_crash(r) for r in kept.values())
    assert first["missing_shards"] == [0]
    assert f"shard job {job0} failed" in capsys.readouterr().out

    again = evaluate(cfg)
    assert again["missing_shards"] == [] and [s["state"] for s in again["shard_jobs"]] == ["finished"]
    assert again["shard_jobs"][0]["job_id"] != job0  # only the cancelled shard was submitted again
    merged = read_records(out / "episodes.jsonl")
    keys = [record_key(r) for r in merged]
    assert len(keys) == len(set(keys)) == 8  # every episode once
    in_shards = [record_key(r) for k in range(2) for r in read_records(out / f"episodes.shard-{k}-of-2.jsonl")]
    assert sorted(in_shards) == sorted(keys)  # none of them was run twice
    by_key = {record_key(r): r for r in merged}
    for key, rec in kept.items():  # the episodes finished before the cancel are the very records kept
        assert by_key[key] == rec
