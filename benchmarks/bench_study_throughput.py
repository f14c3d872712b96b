#!/usr/bin/env python
"""Study runs per CPU-hour: today's runner (one solo job per seed) vs seed ensembles. Prints JSON.

  python benchmarks/bench_study_throughput.py --steps 300      # writes results/bench/study_throughput.json

For each (task, head) the same jobs (the study's seeds, configs/study.yaml's settings with ``--steps``
and eval_every 100) run both ways in this process, interleaved (old first for even pairs, new first for
odd ones): ``old`` = ``runner._run_job`` per seed (train_run + evaluate_policy + the result file), ``new``
= ``ensemble_runner.run_ensemble_job`` (the seeds trained together, each measured by the same code).
Both write result files (to a temporary directory). CPU seconds are ``time.process_time()`` plus the
children's (none expected) with one torch thread; the load average is recorded beside every pair, since
the machine is shared. ``ratio`` = runs per CPU-hour new / old over all pairs (total CPU), and per pair.
Each pair's ``new_parts`` are the ensemble's CPU seconds per part (build, draws, step, validate; the rest
of ``total`` is evaluation and the result files). AdamW's one-off import of torch._dynamo (~2 s, once per
worker process in both runners) is paid before the first measurement.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch  # noqa: E402

from vla_lie_head.study import ensemble as ens  # noqa: E402
from vla_lie_head.study.config import load_study_config  # noqa: E402
from vla_lie_head.study.ensemble_runner import run_ensemble_job  # noqa: E402
from vla_lie_head.study.runner import _run_job, make_jobs  # noqa: E402
from vla_lie_head.utils.config import to_dict  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PAIRS = ["keypose:lie", "keypose:rotmat9", "keypose:l1", "chunk:lie", "chunk:rotmat9", "chunk:l1"]


def cpu_seconds() -> float:
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + kids.ru_utime + kids.ru_stime


def loadavg() -> list[float]:
    return [float(x) for x in Path("/proc/loadavg").read_text().split()[:3]]


def run_old(cfg_dict: dict, jobs, runs_dir: str) -> float:
    c0 = cpu_seconds()
    for j in jobs:
        res = _run_job(cfg_dict, j, False, runs_dir)
        assert res["status"] == "ok", res
    return cpu_seconds() - c0


def run_new(cfg_dict: dict, jobs, runs_dir: str, parts: dict) -> float:
    c0 = cpu_seconds()
    original = ens.train_ensemble

    def timed(*a, **k):  # the ensemble's per-part CPU seconds, from inside the same call
        return original(*a, **k, timings=parts)

    ens_mod_runner = sys.modules["vla_lie_head.study.ensemble_runner"]
    ens_mod_runner.train_ensemble = timed
    try:
        t = cpu_seconds()
        res = run_ensemble_job(cfg_dict, jobs, False, runs_dir)
        parts["total"] = cpu_seconds() - t
    finally:
        ens_mod_runner.train_ensemble = original
    assert all(r["status"] == "ok" for r in res), res
    return cpu_seconds() - c0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--pairs", nargs="+", default=PAIRS, help="task:head")
    ap.add_argument("--seeds", type=int, nargs="+", default=None, help="default: the study's seeds")
    ap.add_argument("--out", default=str(ROOT / "results/bench/study_throughput.json"))
    args = ap.parse_args()
    torch.set_num_threads(1)
    torch.optim.AdamW([torch.zeros(1, requires_grad=True)])  # imports torch._dynamo once, outside the timings
    tmp = tempfile.mkdtemp(prefix="bench_study_")
    rows, old_total, new_total, n_total = [], 0.0, 0.0, 0
    for i, pair in enumerate(args.pairs):
        task, head = pair.split(":")
        updates = {"tasks": [task], "heads": [head], "train": {"steps": args.steps, "eval_every": 100}}
        if args.seeds:
            updates["seeds"] = args.seeds
        results = {}
        load_before = loadavg()
        for way in (("old", "new") if i % 2 == 0 else ("new", "old")):
            cfg = load_study_config(ROOT / "configs/study.yaml", updates={**updates, "output_dir": f"{tmp}/{way}"})
            jobs, _ = make_jobs(cfg, False)
            cfg_dict = to_dict(cfg)
            if way == "old":
                results["old"] = run_old(cfg_dict, jobs, f"{tmp}/runs_old")
            else:
                parts: dict[str, float] = {}
                results["new"] = run_new(cfg_dict, jobs, f"{tmp}/runs_new", parts)
                results["new_parts"] = {k: round(v, 2) for k, v in parts.items()}
        n = len(jobs)
        row = {"pair": pair, "runs": n, "mode": ens.pick_mode(cfg.task_configs.build(task), head, cfg.train),
               "old_cpu_s": round(results["old"], 2), "new_cpu_s": round(results["new"], 2),
               "old_runs_per_cpu_hour": round(3600 * n / results["old"], 1),
               "new_runs_per_cpu_hour": round(3600 * n / results["new"], 1),
               "ratio": round(results["old"] / results["new"], 3), "new_parts": results["new_parts"],
               "loadavg_before": load_before, "loadavg_after": loadavg()}
        rows.append(row)
        print(json.dumps(row), flush=True)
        old_total, new_total, n_total = old_total + results["old"], new_total + results["new"], n_total + n
    out = {"benchmark": "study_throughput", "steps": args.steps, "eval_every": 100,
           "torch": torch.__version__, "python": platform.python_version(), "threads": torch.get_num_threads(),
           "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
           "old_runs_per_cpu_hour": round(3600 * n_total / old_total, 1),
           "new_runs_per_cpu_hour": round(3600 * n_total / new_total, 1),
           "ratio": round(old_total / new_total, 3), "pairs": rows,
           "command": "python benchmarks/bench_study_throughput.py " + " ".join(sys.argv[1:])}
    print(json.dumps(out, indent=1))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
