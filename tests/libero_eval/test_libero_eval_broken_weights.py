"""Broken weights: non-finite ones are refused at load (one line); finite garbage that makes every episode
crash fails the command (exit 1, one line) instead of exiting 0 with a report of nothing."""

from __future__ import annotations

import pytest
import torch
from safetensors.torch import load_file, save_file

from libero_eval.cli.evaluate import all_crashed_lines
from libero_eval.policies import load_policy
from libero_eval.results import read_records

from .test_libero_eval_cli_errors import _eval_args, _policy_dir, _script


def _rewrite_weights(policy, change) -> None:
    path = policy / "model.safetensors"
    state = load_file(str(path))
    save_file({k: change(k, v) for k, v in state.items()}, str(path))


def test_a_nan_in_the_weights_is_refused_at_load_naming_the_file_and_tensor(tmp_path):
    policy = _policy_dir(tmp_path)
    first = sorted(load_file(str(policy / "model.safetensors")))[0]

    def poison(name, v):
        if name == first:
            v = v.clone()
            v.view(-1)[0] = float("nan")
        return v

    _rewrite_weights(policy, poison)
    with pytest.raises(ValueError, match=rf"model.safetensors: tensor '{first}' holds 1 non-finite values"):
        load_policy(str(policy))


def test_the_command_refuses_non_finite_weights_in_one_line(tmp_path, capsys):
    pytest.importorskip("libero.libero")
    policy = _policy_dir(tmp_path)
    _rewrite_weights(policy, lambda k, v: torch.full_like(v, float("inf")) if v.is_floating_point() else v)
    rc = _script("eval_libero").main(_eval_args(policy, tmp_path / "eval"))
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and "non-finite values" in err and "model.safetensors" in err
    assert read_records(tmp_path / "eval" / "episodes.jsonl") == []


def test_all_crashed_lines_names_only_policies_whose_every_episode_crashed():
    result = {"episodes_file": "out/episodes.jsonl", "runs": [
        {"policy_id": "a", "ran": 2, "episodes": 2, "crashes": 2, "first_error": "policy error:\nValueError: boom"},
        {"policy_id": "b", "ran": 2, "episodes": 2, "crashes": 1, "first_error": "x"},
        {"policy_id": "c", "ran": 0, "skipped": 2}]}
    assert all_crashed_lines(result) == [
        "policy a: all 2 episodes crashed (first: ValueError: boom); records in out/episodes.jsonl"]


@pytest.mark.sim
def test_finite_garbage_weights_make_the_command_fail_in_one_line(tmp_path, capsys):
    pytest.importorskip("libero.libero")
    policy = _policy_dir(tmp_path)
    _rewrite_weights(policy, lambda k, v: v * 1e30 if v.is_floating_point() else v)  # finite, useless
    rc = _script("eval_libero").main(_eval_args(policy, tmp_path / "eval"))
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")]
    assert rc == 1
    assert len(err) == 1 and err[0].startswith("error: policy l1-seed0: all 1 episodes crashed (first: ")
    assert "non-finite" in err[0]
    (rec,) = read_records(tmp_path / "eval" / "episodes.jsonl")
    assert rec["error"] is not None and rec["success"] is None
