"""Independent calls as one Slurm job array: the study's runs (``vla-experiment --cluster slurm``).

``slurm_executor`` has the shape of the study runner's ``JobExecutor``: it submits ``fn(*call)`` for every
call as one array task each, waits with a progress bar (finished / running / failed / pending), and reports
each call as it ends. Resuming is the caller's: the study skips every run whose result file exists.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .config import ClusterConfig
from .slurm import JobState, count_states, job_states, make_executor, read_result

OnEnd = Callable[[int, Any, "str | None"], None]


def wait_for(jobs: list[Any], on_end: OnEnd, poll_s: float, label: str, progress: bool = True) -> list[JobState]:
    """Poll until every job has ended; ``on_end(i, result, None)`` or ``on_end(i, None, why)`` once per job."""
    from tqdm import tqdm

    reported: dict[int, JobState] = {}
    bar = tqdm(total=len(jobs), desc=label, unit="job", dynamic_ncols=True, disable=not progress)
    try:
        while len(reported) < len(jobs):
            open_ids = [i for i in range(len(jobs)) if i not in reported]
            states = dict(zip(open_ids, job_states([jobs[i] for i in open_ids])))
            for i, s in states.items():
                if s.state == "finished":
                    on_end(i, read_result(jobs[i])[1], None)
                elif s.state == "failed":
                    on_end(i, None, f"{s.detail} (log: {s.log})")
                else:
                    continue
                reported[i] = s
                bar.update(1)
            bar.set_postfix_str(count_states(list(reported.values()) + [s for i, s in states.items()
                                                                        if i not in reported]))
            if len(reported) < len(jobs):
                time.sleep(poll_s)
    finally:
        bar.close()
    return [reported[i] for i in range(len(jobs))]


def slurm_executor(cc: ClusterConfig, folder: Path, name: str, cpus_per_task: int = 1,
                   say: Callable[[str], None] = print) -> Callable[[Callable[..., Any], list[tuple], OnEnd], None]:
    """Run calls as one array (logs in ``folder/<job id>/``), one CPU each unless ``cc`` says otherwise."""

    def run(fn: Callable[..., Any], calls: list[tuple], on_end: OnEnd) -> None:
        ex = make_executor(cc, folder, name, cpus_per_task=cpus_per_task)
        jobs = ex.map_array(fn, *[list(column) for column in zip(*calls)])
        say(f"[cluster] submitted array {jobs[0].job_id.split('_')[0]} ({len(jobs)} tasks); logs in {folder}")
        wait_for(jobs, on_end, cc.poll_s, f"{name} on slurm")

    return run
