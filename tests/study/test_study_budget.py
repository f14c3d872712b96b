"""The budget check: a longer run counts as moved only beyond 2 seed stds of the base budget."""

from __future__ import annotations

import json

from vla_lie_head.study.budget import budget_rows, load_runs, ranking_rows, render


def _write(root, task, head, seed, steps, ed):
    path = root / "runs" / task / f"{head}-seed{seed}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    curve = [{"step": s, "val_energy": ed + 0.01 * (steps - s) / steps} for s in range(steps // 4, steps + 1, steps // 4)]
    path.write_text(json.dumps({"task": task, "head": head, "seed": seed, "curve": curve,
                                "metrics": {"energy_distance": ed, "precision": 0.5}}))


def test_budget_rows_flag_only_changes_beyond_two_seed_stds(tmp_path):
    base, longer = tmp_path / "base", tmp_path / "long"
    for seed, ed in enumerate([0.30, 0.31, 0.29, 0.30, 0.30]):      # std 0.0071
        _write(base, "delta", "euclidean", seed, 1000, ed)
        _write(base, "delta", "lie", seed, 1000, ed)
    _write(longer, "delta", "euclidean", 0, 2000, 0.25)              # -7 stds: moved
    _write(longer, "delta", "lie", 0, 2000, 0.295)                   # -0.7 stds: not moved
    rows = {(r["head"], r["metric"]): r for r in budget_rows(load_runs(base), load_runs(longer))}
    assert rows[("euclidean", "energy_distance")]["moved"] and rows[("euclidean", "energy_distance")]["base_n"] == 5
    assert not rows[("lie", "energy_distance")]["moved"]
    assert rows[("lie", "precision")]["change_in_stds"] == 0.0        # no spread, no change: not moved
    text = render(list(rows.values()), 1000, 2000)
    assert "2000 steps against the seed spread at 1000 steps" in text and "| euclidean | energy dist." in text


def test_rankings_say_whether_the_best_head_changes_with_the_budget(tmp_path):
    base, longer = tmp_path / "base", tmp_path / "long"
    for seed in range(3):
        _write(base, "chunk", "euclidean", seed, 1000, 0.30 + 0.01 * seed)   # best at the base budget
        _write(base, "chunk", "lie", seed, 1000, 0.40 + 0.01 * seed)
    _write(longer, "chunk", "euclidean", 0, 4000, 0.28)
    _write(longer, "chunk", "lie", 0, 4000, 0.20)                            # best at the longer one
    rows = budget_rows(load_runs(base), load_runs(longer))
    ed = [r for r in rows if r["metric"] == "energy_distance"]
    assert {r["head"]: r["base_same_seeds_mean"] for r in ed} == {"euclidean": 0.30, "lie": 0.40}
    (rank,) = [r for r in ranking_rows(rows) if r["metric"] == "energy_distance"]
    assert rank["base"] == [["euclidean"], ["lie"]] and rank["longer"] == [["lie"], ["euclidean"]]
    assert not rank["same_best"]
    assert "| chunk | energy dist. | euclidean > lie | euclidean > lie | lie > euclidean | **no** |" in render(rows, 1000, 4000)


def test_rankings_join_equal_means_and_a_shared_best_counts_as_the_same(tmp_path):
    base, longer = tmp_path / "base", tmp_path / "long"
    for seed in range(2):
        _write(base, "chunk", "euclidean", seed, 1000, 0.30)
        _write(base, "chunk", "lie", seed, 1000, 0.40)
        _write(longer, "chunk", "euclidean", seed, 4000, 0.20)
        _write(longer, "chunk", "lie", seed, 4000, 0.20)
    (rank,) = [r for r in ranking_rows(budget_rows(load_runs(base), load_runs(longer))) if r["metric"] == "energy_distance"]
    assert rank["longer"] == [["euclidean", "lie"]] and rank["same_best"]
