"""The report on synthetic episode records with known answers."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from libero_eval.report import compare, summarize, to_markdown, write_report

ROOT = Path(__file__).resolve().parents[2]


def make_records(group, seed, successes_per_task, trials=10):
    recs = []
    for task, k in enumerate(successes_per_task):
        for trial in range(trials):
            recs.append({"policy_id": f"{group}-s{seed}", "group": group, "training_seed": seed, "eval_seed": 0,
                         "suite": "libero_10", "task_id": task, "task_name": f"task{task}", "trial": trial,
                         "success": trial < k, "steps": 100, "error": None, "actions_sha": "x"})
    return recs


def test_group_mean_std_and_per_policy_wilson():
    recs = []
    for seed, ks in enumerate([[9, 8], [10, 8], [9, 9]]):
        recs += make_records("lie", seed, ks)
    recs.append({**recs[0], "trial": 99, "success": None, "steps": None, "error": "policy error: x"})
    s = summarize(recs, n_boot=500, crashes="exclude")
    g = s["groups"]["lie"]
    rates = [0.85, 0.90, 0.90]
    assert g["mean"] == pytest.approx(np.mean(rates)) and g["std"] == pytest.approx(np.std(rates, ddof=1))
    assert g["crashes"] == 1 and g["episodes"] == 60
    p = s["policies"]["lie-s0"]
    assert p["n"] == 20 and p["successes"] == 17 and p["crashes"] == 1  # excluded: the crash is not a failure
    assert p["wilson"][0] < 0.85 < p["wilson"][1]
    assert g["by_task"]["libero_10/0"]["mean"] == pytest.approx(28 / 30)
    lo, hi = g["bootstrap_ci"]
    assert lo <= g["mean"] <= hi


def test_paired_comparison_counts_and_verdict():
    a = make_records("lie", 0, [10, 10])
    b = make_records("l1", 0, [9, 10])  # b fails trial 9 of task 0 only
    cmp = compare("lie", a, "l1", b, n_boot=500)
    assert (cmp["pairs"], cmp["a_only"], cmp["b_only"], cmp["both"]) == (20, 1, 0, 19)
    assert cmp["mcnemar_p"] == pytest.approx(1.0) and not cmp["significant"]
    assert "NOT significant" in cmp["statement"]
    strong_a = make_records("lie", 0, [10, 10], trials=10)
    weak_b = make_records("l1", 0, [0, 2], trials=10)
    cmp = compare("lie", strong_a, "l1", weak_b, n_boot=500)
    assert cmp["a_only"] == 18 and cmp["mcnemar_p"] == pytest.approx(2 / 2**18) and cmp["significant"]
    assert cmp["diff"] == pytest.approx(0.9)


def test_summary_markdown_and_files(tmp_path):
    recs = make_records("lie", 0, [9, 8]) + make_records("l1", 0, [8, 8])
    path = tmp_path / "ep.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in recs))
    files = write_report([path], tmp_path / "rep", n_boot=300)
    md = Path(files["markdown"]).read_text()
    assert "| lie | 1 | 20 | 85.00" in md and "not significant" in md
    assert Path(files["plot"]).stat().st_size > 1000
    data = json.loads(Path(files["json"]).read_text())
    assert data["comparisons"][0]["a"] == "l1" and data["comparisons"][0]["pairs"] == 20
    with pytest.raises(KeyError, match="neither a group nor a policy id"):
        summarize(recs, [("lie", "oft")])
    assert "Paired comparisons" in to_markdown(summarize(recs, n_boot=100))


def test_report_cli_merges_shards(tmp_path):
    recs = make_records("lie", 0, [9, 8]) + make_records("l1", 0, [8, 8])
    half = len(recs) // 2
    (tmp_path / "a.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs[:half + 3]))
    (tmp_path / "b.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs[half:]))
    out = subprocess.run([sys.executable, str(ROOT / "scripts" / "report.py"), str(tmp_path / "a.jsonl"),
                          str(tmp_path / "b.jsonl"), "--merge-to", str(tmp_path / "m.jsonl"), "--out",
                          str(tmp_path / "rep"), "--bootstrap", "200"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "40 episodes, 3 duplicates" in out.stdout
    assert len((tmp_path / "m.jsonl").read_text().splitlines()) == 40
    bad = subprocess.run([sys.executable, str(ROOT / "scripts" / "report.py"), str(tmp_path / "none.jsonl"),
                          "--out", str(tmp_path / "rep")], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "no such episode file" in bad.stderr


def test_a_crash_is_a_failure_by_default_as_oft_counts_it_and_every_rate_shows_the_crashes():
    recs = make_records("lie", 0, [9, 8])
    recs.append({**recs[0], "trial": 99, "success": None, "steps": None, "error": "policy error: x"})
    recs.append({**recs[0], "suite": "libero_10_swap", "trial": 0, "success": None, "error": "policy error: y"})
    s = summarize(recs, n_boot=200)
    p = s["policies"]["lie-s0"]
    assert (p["n"], p["successes"], p["crashes"]) == (22, 17, 2)  # OFT: 17 of 22 trials
    assert s["groups"]["lie"]["crashes"] == 2 and s["groups"]["lie"]["episodes"] == 22
    assert s["policies"]["lie-s0"]["by_task"]["libero_10/0"]["crashes"] == 1
    assert s["by_suite"]["lie"]["libero_10_swap"] == {**s["by_suite"]["lie"]["libero_10_swap"], "n": 1, "rate": 0.0,
                                                      "crashes": 1}
    md = to_markdown(s)
    assert "2 crashes (counted as failures, as OpenVLA-OFT counts them)" in md
    assert "| libero_10/0 task0 | 81.82 (1) |" in md  # 9 successes of 11 trials, 1 of them a crash
    assert "| lie | libero_10_swap | 1 | 0.00 | " in md and md.count("crashes") >= 4
    excluded = summarize(recs, n_boot=200, crashes="exclude")
    assert (excluded["policies"]["lie-s0"]["n"], excluded["policies"]["lie-s0"]["crashes"]) == (20, 2)
    assert "2 crashes (excluded from rates)" in to_markdown(excluded)


def test_the_report_command_takes_the_crash_rule(tmp_path):
    recs = make_records("lie", 0, [1], trials=1) + [{**make_records("lie", 0, [1], trials=1)[0], "trial": 1,
                                                     "success": None, "error": "boom"}]
    path = tmp_path / "ep.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in recs))
    from libero_eval.cli.report import main

    assert main([str(path), "--out", str(tmp_path / "a"), "--bootstrap", "50"]) == 0
    assert json.loads((tmp_path / "a" / "summary.json").read_text())["policies"]["lie-s0"]["rate"] == 0.5
    assert main([str(path), "--out", str(tmp_path / "b"), "--bootstrap", "50", "--crashes", "exclude"]) == 0
    assert json.loads((tmp_path / "b" / "summary.json").read_text())["policies"]["lie-s0"]["rate"] == 1.0


def test_the_evaluation_result_line_scores_crashes_by_the_job_rule():
    from libero_eval.cli.evaluate import result_lines

    run = {"policy_id": "p", "ran": 4, "skipped": 0, "episodes": 4, "crashes": 1, "successes": 2, "wall_s": 60.0}
    failure = result_lines({"episodes_file": "e.jsonl", "runs": [run], "crashes": "failure"})[0]
    assert failure.startswith("p: 2/4 successes (50.0%), 1 crashes (counted as failures)")
    exclude = result_lines({"episodes_file": "e.jsonl", "runs": [run], "crashes": "exclude"})[0]
    assert exclude.startswith("p: 2/3 successes (66.7%), 1 crashes (left out)")
