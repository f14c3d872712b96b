"""Records that cannot be reused by mistake: a job whose settings or weights differ from its output's records
is refused before anything runs, two policies of one job never share an id, exports are named by their run."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from libero_eval.config import EvalJobConfig
from libero_eval.env import EpisodeSpec
from libero_eval.evaluate import evaluate
from libero_eval.identity import check_consistent, fingerprint_directory
from libero_eval.policies import directory_policy_id, load_policy, local_identity
from libero_eval.runner import RunnerOptions
from libero_eval.run_records import episode_record
from libero_eval.suites import TaskInfo

from .test_libero_eval_cli_errors import _policy_dir


def _job(out: Path, policy: str = "zero", **kw) -> EvalJobConfig:
    base = dict(policies=[policy], suite="libero_10", tasks=[0], seeds=[0], trials_per_task=1, max_steps=8,
                workers=1, out=str(out), progress=False, summary=False)
    return EvalJobConfig(**{**base, **kw})


def _record_all(cfg: EvalJobConfig, policy: str = "zero", **options) -> None:
    """Write, as a finished run would have, a record of every episode of ``cfg`` (no simulator needed)."""
    lp = load_policy(policy, name=cfg.policies[0].name)
    opts = RunnerOptions(workers=1, **options)
    task = TaskInfo("libero_10", 0, "task0", "do it", "task0.bddl", 50)
    rec = episode_record(lp, EpisodeSpec(0, "libero_10", 0, 0, cfg.max_steps), task, opts,
                         {"success": False, "steps": 8, "seconds": 1.0}, None, 0, 1)
    path = Path(cfg.out) / "episodes.jsonl"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(rec) + "\n")


@pytest.fixture(autouse=True)
def _needs_libero():
    pytest.importorskip("libero.libero")


def test_the_same_job_again_has_nothing_to_run(tmp_path):
    cfg = _job(tmp_path / "eval")
    _record_all(cfg)
    assert evaluate(cfg)["runs"] == [{"policy_id": "zero", "ran": 0, "skipped": 1}]


@pytest.mark.parametrize("setting, new, old", [("max_steps", 9, "8"), ("proprio_rotation", "shortest", "'robosuite'"),
                                               ("policy_batching", "batched", "'per_sample'"),
                                               ("noise_seeding", "episode", "'chunk'")])
def test_a_job_with_other_settings_is_refused_naming_the_setting(tmp_path, setting, new, old):
    _record_all(_job(tmp_path / "eval"))
    with pytest.raises(ValueError, match=rf"policy zero's records were made with {setting}={old}, this job has "
                                         rf"'?{new}'?; .* start fresh with another --out"):
        evaluate(_job(tmp_path / "eval", **{setting: new}))


def test_records_of_an_older_harness_are_refused(tmp_path):
    cfg = _job(tmp_path / "eval")
    _record_all(cfg)
    path = tmp_path / "eval" / "episodes.jsonl"
    rec = json.loads(path.read_text())
    del rec["harness_version"], rec["policy_fingerprint"]
    path.write_text(json.dumps(rec) + "\n")
    with pytest.raises(ValueError, match=r"made with policy_fingerprint=None \(recorded by an older harness\)"):
        evaluate(cfg)


def test_another_policy_with_the_same_directory_name_is_refused(tmp_path):
    first = _policy_dir(tmp_path / "run_a")  # .../run_a/l1-seed0
    other = _policy_dir(tmp_path / "run_b")
    blob = other / "model.safetensors"
    data = bytearray(blob.read_bytes())
    data[-1] ^= 1  # other weights, same directory name
    blob.write_bytes(bytes(data))
    assert directory_policy_id(first) == directory_policy_id(other) == "l1-seed0"
    assert local_identity(str(first))[1] != local_identity(str(other))[1]
    cfg = _job(tmp_path / "eval", policy=str(first))
    _record_all(cfg, str(first))
    with pytest.raises(ValueError, match=r"policy l1-seed0's records were made with policy_fingerprint='sha256:"):
        evaluate(_job(tmp_path / "eval", policy=str(other)))


def test_two_policies_with_one_id_in_one_job_are_refused(tmp_path):
    a = _policy_dir(tmp_path / "run_a")
    b = tmp_path / "run_b" / "l1-seed0"
    shutil.copytree(a, b)
    with pytest.raises(ValueError, match=r"both have the policy id 'l1-seed0': the second would be skipped"):
        evaluate(_job(tmp_path / "eval", policies=[str(a), str(b)]))


def test_exported_policies_are_named_by_their_run(tmp_path):
    for run in ("lie-seed1", "lie-seed2"):
        (tmp_path / run / "policy-step_00000250").mkdir(parents=True)
    (tmp_path / "lie-seed1" / "policy").mkdir()
    assert directory_policy_id(tmp_path / "lie-seed1" / "policy-step_00000250") == "lie-seed1-step_00000250"
    assert directory_policy_id(tmp_path / "lie-seed2" / "policy-step_00000250") == "lie-seed2-step_00000250"
    assert directory_policy_id(tmp_path / "lie-seed1" / "policy") == "lie-seed1"


def test_a_fingerprint_changes_with_any_file_and_not_with_hidden_ones(tmp_path):
    d = _policy_dir(tmp_path)
    before = fingerprint_directory(d)
    (d / ".lock").write_text("x")
    assert fingerprint_directory(d) == before
    cfg = json.loads((d / "config.json").read_text())
    (d / "config.json").write_text(json.dumps({**cfg, "note": 1}))
    assert fingerprint_directory(d) != before


def test_a_report_refuses_one_policy_id_with_two_identities():
    rec = {"policy_id": "p", "suite": "libero_10", "policy_fingerprint": "sha256:a", "max_steps": 520}
    check_consistent([("a.jsonl", rec), ("a.jsonl", dict(rec))])
    with pytest.raises(ValueError, match=r"policy id 'p': records disagree on policy_fingerprint \('sha256:a' in "
                                         r"a.jsonl, 'sha256:b' in b.jsonl\)"):
        check_consistent([("a.jsonl", rec), ("b.jsonl", {**rec, "policy_fingerprint": "sha256:b"})])
    with pytest.raises(ValueError, match=r"disagree on max_steps \(520 in a.jsonl, 20 in b.jsonl\)"):
        check_consistent([("a.jsonl", rec), ("b.jsonl", {**rec, "max_steps": 20})])


def test_merging_shards_of_two_experiments_under_one_id_is_refused(tmp_path):
    from libero_eval.results import merge_files

    base = {"policy_id": "p", "eval_seed": 0, "suite": "libero_10", "task_id": 0, "success": True, "steps": 3,
            "error": None, "policy_fingerprint": "sha256:a", "max_steps": 520}
    (tmp_path / "s0.jsonl").write_text(json.dumps({**base, "trial": 0}) + "\n")
    (tmp_path / "s1.jsonl").write_text(json.dumps({**base, "trial": 1, "policy_fingerprint": "sha256:b"}) + "\n")
    with pytest.raises(ValueError, match=r"policy id 'p': records disagree on policy_fingerprint"):
        merge_files([tmp_path / "s0.jsonl", tmp_path / "s1.jsonl"], tmp_path / "all.jsonl")
    assert not (tmp_path / "all.jsonl").exists()


def test_records_from_before_noise_seeding_was_recorded_count_as_per_chunk(tmp_path):
    """Every record written before ``noise_seeding`` existed was seeded per chunk: it resumes under 'chunk' and
    is refused under 'episode' (a different experiment), and a report pools it with new per-chunk records."""
    cfg = _job(tmp_path / "eval")
    _record_all(cfg)
    path = tmp_path / "eval" / "episodes.jsonl"
    rec = json.loads(path.read_text())
    assert rec["noise_seeding"] == "chunk"
    old = {k: v for k, v in rec.items() if k != "noise_seeding"}
    path.write_text(json.dumps(old) + "\n")
    assert evaluate(cfg)["runs"] == [{"policy_id": "zero", "ran": 0, "skipped": 1}]
    with pytest.raises(ValueError, match=r"made with noise_seeding='chunk' \(recorded by an older harness\), this job "
                                         r"has 'episode'"):
        evaluate(_job(tmp_path / "eval", noise_seeding="episode"))
    check_consistent([("old", old), ("new", {**rec, "trial": 1})])
    with pytest.raises(ValueError, match="records disagree on noise_seeding"):
        check_consistent([("old", old), ("new", {**rec, "trial": 1, "noise_seeding": "episode"})])
