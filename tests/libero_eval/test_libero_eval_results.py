"""Episode files: durable appends, truncated-line repair, resume keys, shard merge."""

import json
import logging

import pytest

from libero_eval.results import EpisodeWriter, latest_by_key, merge_files, read_records


def rec(task=0, trial=0, success=True, steps=100, error=None, policy="p", seed=0, sha="aa"):
    return {"policy_id": policy, "eval_seed": seed, "suite": "libero_10", "task_id": task, "trial": trial,
            "success": None if error else success, "steps": None if error else steps, "error": error,
            "actions_sha": None if error else sha}


def test_append_and_read_back(tmp_path):
    path = tmp_path / "ep.jsonl"
    with EpisodeWriter(path) as w:
        assert w.existing == []
        w.append(rec(0, 0))
        w.append(rec(0, 1, success=False))
    assert [r["trial"] for r in read_records(path)] == [0, 1]
    assert path.read_text().endswith("\n")


def test_truncated_last_line_is_repaired_with_a_message(tmp_path, caplog):
    path = tmp_path / "ep.jsonl"
    good = [rec(0, i) for i in range(3)]
    path.write_text("".join(json.dumps(r) + "\n" for r in good) + '{"policy_id": "p", "eval_se')
    with caplog.at_level(logging.WARNING):
        assert len(read_records(path)) == 3  # reading alone never modifies
    assert "truncated" in caplog.text and path.read_text().endswith("eval_se")
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        with EpisodeWriter(path) as w:
            assert [r["trial"] for r in w.existing] == [0, 1, 2]
            w.append(rec(0, 3))
    assert "removed a truncated last line" in caplog.text
    assert [r["trial"] for r in read_records(path)] == [0, 1, 2, 3]


def test_complete_last_record_without_newline_is_kept(tmp_path):
    path = tmp_path / "ep.jsonl"
    path.write_text(json.dumps(rec(0, 0)) + "\n" + json.dumps(rec(0, 1)))
    with EpisodeWriter(path) as w:
        assert len(w.existing) == 2
        w.append(rec(0, 2))
    assert [r["trial"] for r in read_records(path)] == [0, 1, 2]


def test_corrupt_line_in_the_middle_is_an_error(tmp_path):
    path = tmp_path / "ep.jsonl"
    path.write_text(json.dumps(rec(0, 0)) + "\nnot json\n" + json.dumps(rec(0, 1)) + "\n")
    with pytest.raises(ValueError, match=r"ep.jsonl:2: not a JSON episode record"):
        read_records(path)


def test_latest_by_key_prefers_completed_records():
    crash = rec(0, 0, error="policy error: boom")
    done = rec(0, 0, success=False)
    later_dup = rec(0, 0, success=True)
    out = latest_by_key([crash, done, later_dup, rec(1, 0)])
    assert out[("p", 0, "libero_10", 0, 0)] is done and len(out) == 2
    assert latest_by_key([crash])[("p", 0, "libero_10", 0, 0)] is crash
    with pytest.raises(KeyError, match="trial"):
        latest_by_key([{"policy_id": "p", "eval_seed": 0, "suite": "s", "task_id": 0}])


def test_merge_shards_dedups_and_reports_conflicts(tmp_path):
    a, b = tmp_path / "a.jsonl", tmp_path / "b.jsonl"
    a.write_text("".join(json.dumps(r) + "\n" for r in [rec(0, 0), rec(0, 1, error="worker failed"), rec(0, 2)]))
    b.write_text("".join(json.dumps(r) + "\n" for r in [rec(0, 0), rec(0, 1, success=False), rec(0, 2, success=False, sha="bb"), rec(1, 0)]))
    out = tmp_path / "merged.jsonl"
    report = merge_files([a, b], out)
    merged = read_records(out)
    assert report.merged == len(merged) == 4
    assert report.duplicates == 1 and report.superseded_crashes == 1
    assert len(report.conflicts) == 1 and report.conflicts[0]["key"]["trial"] == 2
    by_trial = {(r["task_id"], r["trial"]): r for r in merged}
    assert by_trial[(0, 1)]["error"] is None and by_trial[(0, 2)]["success"] is True  # first kept
    with pytest.raises(FileNotFoundError, match="missing.jsonl"):
        merge_files([tmp_path / "missing.jsonl"], out)


@pytest.mark.parametrize("field, value, expected", [
    ("success", "yes", "true, false or null"), ("success", "false", "true, false or null"),
    ("success", 1, "true, false or null"), ("task_id", True, "an integer"), ("trial", 1.5, "an integer"),
    ("policy_id", 3, "a string"), ("error", 0, "a string or null"), ("steps", "100", "an integer or null"),
])
def test_a_field_of_the_wrong_type_is_refused_naming_file_line_field_value(tmp_path, field, value, expected):
    path = tmp_path / "ep.jsonl"
    path.write_text(json.dumps(rec(0, 0)) + "\n" + json.dumps({**rec(0, 1), field: value}) + "\n")
    with pytest.raises(ValueError) as err:
        read_records(path)
    assert str(err.value) == f"{path}:2: field {field!r} is {json.dumps(value)} (expected {expected})"


def test_a_finished_record_without_an_outcome_is_refused(tmp_path):
    path = tmp_path / "ep.jsonl"
    path.write_text(json.dumps({**rec(0, 0), "success": None}) + "\n")
    with pytest.raises(ValueError, match=r"ep.jsonl:1: field 'success' is null in a record without an error"):
        read_records(path)


def test_the_report_command_refuses_a_string_success_in_one_line(tmp_path, capsys):
    from libero_eval.cli.report import main

    path = tmp_path / "ep.jsonl"
    lines = [rec(0, i, success=False) for i in range(19)] + [{**rec(0, 19), "success": "yes"}]
    path.write_text("".join(json.dumps(r) + "\n" for r in lines))
    assert main([str(path), "--out", str(tmp_path / "report")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"error: {path}:20: field 'success' is \"yes\" (expected true, false or null)"
    assert not (tmp_path / "report" / "summary.md").exists()
