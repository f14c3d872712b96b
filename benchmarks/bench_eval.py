#!/usr/bin/env python
"""Simulator throughput of the evaluation harness; prints JSON.

For 1 and 2 workers (``--workers``): simulator steps per second with warm environments, policy time
per step, the share of wall time spent waiting on the policy, and the projected wall time of a full
500-episode ``libero_10`` run here and on 16 and 64 cores. The projection assumes one worker per
core, throughput linear in workers (check the measured 2-vs-1
ratio), and a policy that keeps up (on a GPU the batched call is cheap). Each run records the thread
variables its workers started with (``libero_eval/cpu_share.py``: usable cores // workers unless set) and
the 1-minute load average before and after it: on a shared machine the ratio is only as good as the quiet.

  python benchmarks/bench_eval.py --policy zero --workers 1 2 --episodes-per-worker 2 --max-steps 24
  python benchmarks/bench_eval.py --policy runs/lie-seed0/policy --device cuda
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from libero_eval.config import EvalJobConfig  # noqa: E402
from libero_eval.cpu_share import THREAD_VARS, usable_cores  # noqa: E402
from libero_eval.evaluate import build_specs  # noqa: E402
from libero_eval.policies import load_policy  # noqa: E402
from libero_eval.protocol import NUM_WAIT_STEPS  # noqa: E402
from libero_eval.runner import Job, RunnerOptions, WorkerPool  # noqa: E402
from libero_eval.suites import max_steps_for, select_tasks  # noqa: E402


def _jobs(task: int, trials: range, max_steps: int) -> list[Job]:
    cfg = EvalJobConfig(suite="libero_10", seeds=[0], trials_per_task=trials.stop, tasks=[task], max_steps=max_steps)
    specs = build_specs(cfg, select_tasks("libero_10", [task]))
    return [Job(s, t) for s, t in specs if s.trial in trials]


def measure(policy_spec: str, device: str, workers: int, episodes_per_worker: int, max_steps: int, task: int,
            worker_threads: int | None = None) -> dict:
    lp = load_policy(policy_spec, device)
    load_before = os.getloadavg()
    with WorkerPool(RunnerOptions(workers=workers, worker_threads=worker_threads)) as pool:
        threads = {var: os.environ.get(var, str(pool.threads)) for var in THREAD_VARS}  # what each worker got
        t0 = time.perf_counter()
        pool.run(lp, _jobs(task, range(workers), 1), lambda r: None, progress=False)  # build the environments
        startup = time.perf_counter() - t0
        n = workers * episodes_per_worker
        stats = pool.run(lp, _jobs(task, range(workers, workers + n), max_steps), lambda r: None, progress=False)
    d = stats.to_dict()
    return {
        "workers": workers, "episodes": n, "max_steps": max_steps, "startup_s": startup,
        "wall_s": stats.wall_s, "env_steps": stats.policy_steps + stats.wait_steps,
        "steps_per_s": d["steps_per_s"], "policy_s_per_step": d["policy_s_per_step"],
        "policy_share": d["policy_share"], "mean_batch": d["mean_batch"],
        "reset_s_per_episode": stats.reset_s / max(1, stats.episodes),
        "step_s_per_step_in_worker": stats.step_s / max(1, stats.policy_steps),
        "episode_s_per_worker": stats.wall_s * workers / n,
        "crashes": stats.crashes, "worker_thread_env": threads,
        "load_average_1min_before_after": [round(load_before[0], 2), round(os.getloadavg()[0], 2)],
    }


def project(one: dict, cores: int, steps_per_episode: int, episodes: int = 500, tasks: int = 10) -> dict:
    """Wall time of ``episodes`` episodes with one worker per core, from the per-worker costs measured
    in ``one`` (a 1-worker run for other machines; the largest run for this one)."""
    workers = max(1, cores)
    per_step = one["step_s_per_step_in_worker"] + (one["policy_s_per_step"] or 0.0)
    episode_s = one["reset_s_per_episode"] + (steps_per_episode + NUM_WAIT_STEPS) * per_step
    builds = math.ceil(tasks / workers) * one["startup_s"]  # each worker builds its task's environment
    wall = math.ceil(episodes / workers) * episode_s + builds
    return {"cores": cores, "workers": workers, "episode_s": episode_s, "hours": wall / 3600.0}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policy", default="zero", help="zero | random | a policy directory")
    p.add_argument("--device", default="cpu")
    p.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    p.add_argument("--episodes-per-worker", type=int, default=2)
    p.add_argument("--max-steps", type=int, default=24)
    p.add_argument("--task", type=int, default=0)
    p.add_argument("--worker-threads", type=int, default=None,
                   help="threads per worker for llvmpipe/OpenMP/BLAS (default: usable cores // workers)")
    p.add_argument("--out", help="also write the JSON here")
    a = p.parse_args()
    runs = [measure(a.policy, a.device, w, a.episodes_per_worker, a.max_steps, a.task, a.worker_threads)
            for w in a.workers]
    result = {"policy": a.policy, "device": a.device, "cpu_count": os.cpu_count(), "usable_cores": usable_cores(),
              "mujoco_gl": os.environ.get("MUJOCO_GL", "egl (default)"), "runs": runs}
    by_w = {r["workers"]: r for r in runs}
    if 1 in by_w and 2 in by_w:
        result["speedup_2_vs_1"] = by_w[2]["steps_per_s"] / by_w[1]["steps_per_s"]
    if 1 in by_w:
        limit = max_steps_for("libero_10")
        result["projection_full_libero_10"] = {
            "assumption": "500 episodes; every episode at the 520-step limit (upper bound) or 300 steps",
            "at_limit": [project(by_w[1], c, limit) for c in (16, 64)],
            "at_300_steps": [project(by_w[1], c, 300) for c in (16, 64)],
        }
        big = by_w[max(by_w)]  # this machine: per-worker costs as measured with the most workers
        result["projection_full_libero_10"]["this_machine"] = {
            "measured_with_workers": big["workers"],
            "at_limit": project(big, big["workers"], limit), "at_300_steps": project(big, big["workers"], 300),
        }
    text = json.dumps(result, indent=2)
    print(text)
    if a.out:
        Path(a.out).write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
