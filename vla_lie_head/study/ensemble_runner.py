"""The study's jobs of one task x head, trained as one seed ensemble (:mod:`.ensemble`) in one worker.

Each seed's result file is what :func:`.runner._run_job` writes for it (same keys, same curve and
metrics up to the ensemble's float32 tolerance), plus ``ensemble``: the seeds trained together and their
shared CPU seconds; ``cpu_seconds`` / ``train_seconds`` / ``total_seconds`` are the ensemble's divided
evenly among its seeds (the per-run cost), so sums over runs stay the study's cost.
"""

from __future__ import annotations

import time
import traceback
from collections import defaultdict

import torch

from vla_lie_head.utils.config import from_dict

from .config import StudyConfig
from .ensemble import train_ensemble, use_member_rng
from .evaluate import make_test_set
from .runner import StudyJob, effective_configs, head_settings, measure_run, write_run


def group_jobs(jobs: list[StudyJob]) -> list[list[StudyJob]]:
    """Jobs grouped by (task, head, variant), in first-seen order: the seeds an ensemble trains together."""
    groups: dict[tuple[str, str, str | None], list[StudyJob]] = defaultdict(list)
    for j in jobs:
        groups[(j.task, j.head, j.variant)].append(j)
    return list(groups.values())


def run_ensemble_job(cfg_dict: dict, jobs: list[StudyJob], quick: bool, runs_dir: str,
                     mode: str | None = None) -> list[dict]:
    """Train the seeds of ``jobs`` (one task x head) together, then measure and write each as its solo job."""
    torch.set_num_threads(1)
    cfg = from_dict(StudyConfig, cfg_dict, "study")
    train, ev, _, _ = effective_configs(cfg, quick)
    task_name, head, variant = jobs[0].task, jobs[0].head, jobs[0].variant
    task = cfg.task_configs.build(task_name)
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        members = train_ensemble(task, head, [j.seed for j in jobs], train,
                                 head_settings(cfg, task_name, variant), mode=mode)
        train_s = time.perf_counter() - t0
        test = make_test_set(task, ev)
        metrics = []
        for m, job in zip(members, jobs):
            use_member_rng(m)  # the global RNG as the solo run leaves it
            metrics.append(measure_run(m.policy, task, test, ev, job))
    except Exception as e:  # a failed ensemble is recorded for each of its jobs, the others go on
        status = f"failed: {type(e).__name__}: {e}"
        return [{"name": j.name, "status": status, "traceback": traceback.format_exc(limit=6)} for j in jobs]
    total_s, cpu_s, n = time.perf_counter() - t0, time.process_time() - c0, len(jobs)
    out = []
    for job, m, met in zip(jobs, members, metrics):
        write_run(job, m.policy, m.curve, met, quick, runs_dir, train_seconds=train_s / n,
                  total_seconds=total_s / n, cpu_seconds=cpu_s / n,
                  ensemble={"seeds": [j.seed for j in jobs], "cpu_seconds": cpu_s, "total_seconds": total_s})
        out.append({"name": job.name, "status": "ok", "seconds": total_s / n})
    return out


__all__ = ["group_jobs", "run_ensemble_job"]
