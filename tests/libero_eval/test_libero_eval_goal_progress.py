"""The goal-progress summary of episode records (libero_eval/goal_progress.py)."""

from __future__ import annotations

import json

from libero_eval.goal_progress import goal_progress, main, markdown

SOUP, SAUCE = "in alphabet_soup_1 basket_1_contain_region", "in tomato_sauce_1 basket_1_contain_region"


def _rec(pid: str, trial: int, goals: dict | None, group: str = "l1") -> dict:
    rec = {"policy_id": pid, "eval_seed": 0, "suite": "libero_10", "task_id": 0, "trial": trial, "group": group,
           "success": bool(goals) and all(goals.values()), "error": None, "steps": 100}
    if goals is not None:
        rec["goals"] = goals
    return rec


def test_counts_episodes_by_goals_met_and_each_goal_rate():
    recs = [_rec("a", 0, {SOUP: True, SAUCE: True}), _rec("a", 1, {SOUP: True, SAUCE: False}),
            _rec("a", 2, {SOUP: False, SAUCE: False}), _rec("a", 3, {SOUP: True, SAUCE: False}),
            _rec("a", 4, None)]                                   # written before records carried goals: unknown
    p = goal_progress(recs)["a"]
    assert (p["episodes"], p["with_goals"], p["num_goals"]) == (5, 4, 2)
    assert p["met_counts"] == [1, 2, 1]
    assert p["goal_rates"] == {SOUP: 0.75, SAUCE: 0.25}
    assert p["success_rate"] == 0.25 == p["met_counts"][-1] / p["with_goals"]
    assert "| a | l1 | 5 (4) | 1 / 2 / 1 | alphabet_soup_1 75%, tomato_sauce_1 25% |" in markdown({"a": p})


def test_a_duplicate_episode_counts_once_and_the_cli_reads_files(tmp_path, capsys):
    path = tmp_path / "episodes.jsonl"   # the first completed record stands, as everywhere in the harness
    lines = [_rec("b", 0, {SOUP: False, SAUCE: False}), _rec("b", 0, {SOUP: True, SAUCE: False})]
    path.write_text("".join(json.dumps(r) + "\n" for r in lines))
    main([str(path), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert out["b"]["episodes"] == 1 and out["b"]["met_counts"] == [1, 0, 0]
