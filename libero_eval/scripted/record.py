"""Scripted demos from fresh placements, in parallel workers, written in LIBERO's raw layout.

Attempt ``k`` of a task is a pure function of (record seed, task, k): its placement seed
(``rollout.placement_seed``) and its choices (``choices.draw``). Workers run attempts in index order;
a task is done once its first ``demos_per_task`` successes are known (every attempt before the last of
them finished) or ``max_attempts`` were made. The kept demos are those first successes, written in
attempt order: whatever the number of workers, the same command writes the same arrays. Attempts that
ran in parallel past the last kept one are dropped. Finished attempts are kept in a store beside the
output (``attempt_store``) until the task's file is written (atomically), so a crashed recording is
resumed by running the same command again; a task whose file is complete is not recorded again.
"""

from __future__ import annotations

import json
import logging
import os
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable

import h5py

from ..suites import TaskInfo, max_steps_for, select_tasks
from .attempt_store import AttemptStore
from .execution_noise import ExecutionNoise
from .plans import plan_for
from .rollout import Attempt
from .takeover import Takeover

log = logging.getLogger(__name__)
METAINFO = "scripted_metainfo.json"


@dataclass(frozen=True)
class RecordConfig:
    """One recording: which tasks, how many demos, from which seed, with how many worker processes."""

    suite: str
    tasks: tuple[int | str, ...]
    out_dir: str
    demos_per_task: int = 50
    max_attempts: int | None = None  # per task; None: 2 * demos_per_task + 10
    record_seed: int = 0
    workers: int = 1
    execution_noise: float = 0.0  # DART: sigma per motion dimension, action units (execution_noise.py); 0: none
    noise_hold: int = 8  # steps each perturbation is held for (OFT's open-loop chunk)
    # DAgger: policy directories that drive each attempt's first steps, the expert labels and finishes (takeover.py)
    takeover_drivers: tuple[str, ...] = ()
    takeover_max_chunks: int = 40  # the longest prefix, in chunks of 8 steps

    def __post_init__(self) -> None:
        ExecutionNoise(self.execution_noise, self.noise_hold)  # refuses a bad value by name
        self.takeover  # ... and a driver that is not a policy directory
        for name in ("demos_per_task", "workers"):
            if getattr(self, name) < 1:
                raise ValueError(f"RecordConfig.{name}: expected >= 1, got {getattr(self, name)}")
        if self.max_attempts is not None and self.max_attempts < self.demos_per_task:
            raise ValueError(f"RecordConfig.max_attempts: {self.max_attempts} is fewer than demos_per_task "
                             f"({self.demos_per_task})")

    @property
    def attempt_cap(self) -> int:
        return self.max_attempts if self.max_attempts is not None else 2 * self.demos_per_task + 10

    @property
    def noise(self) -> ExecutionNoise:
        return ExecutionNoise(self.execution_noise, self.noise_hold)

    @property
    def takeover(self) -> Takeover:
        return Takeover(tuple(self.takeover_drivers), self.takeover_max_chunks)


# The sources an attempt's result depends on (the recorder's own bookkeeping is not among them).
EXPERT_SOURCES = ("scripted/choices.py", "scripted/execution_noise.py", "scripted/motion.py", "scripted/pick_place.py",
                  "scripted/plans.py", "scripted/policy.py", "scripted/rollout.py", "scripted/takeover.py", "privileged.py",
                  "env.py")


def expert_fingerprint() -> str:
    """The code that makes an attempt: attempts of other code are never mixed into one file."""
    from ..identity import fingerprint_text

    root = Path(__file__).resolve().parent.parent
    return fingerprint_text(*(f"{name}\n{(root / name).read_text()}" for name in EXPERT_SOURCES))


def attempt_identity(task: TaskInfo, cfg: RecordConfig) -> dict[str, Any]:
    """What an attempt's result depends on (the store's ``identity.json``)."""
    ident = {"suite": task.suite, "task": task.name, "task_id": task.task_id, "record_seed": cfg.record_seed,
             "max_steps": max_steps_for(task.suite), "expert": expert_fingerprint()}
    if cfg.noise.active:  # a noiseless recording's identity is what it was before the option existed
        ident["execution_noise"] = {"sigma": cfg.execution_noise, "hold": cfg.noise_hold}
    if cfg.takeover.active:  # the drivers' weights, not only their paths
        ident["takeover"] = cfg.takeover.identity()
    return ident


def collect_attempts(submit: Callable[[int], Future], finished: dict[int, Attempt], want: int, cap: int,
                     workers: int, on_result: Callable[[Attempt], None]) -> list[Attempt]:
    """Run attempts 0, 1, ... (``submit(k)``; the ``finished`` ones are not rerun) until the first ``want``
    successes or ``cap`` attempts are known; returns attempts 0..K in order, K the last kept success (or cap - 1).

    Attempt k is started only while fewer than ``want`` successes are known among attempts before k, so at
    most ``workers - 1`` attempts run past the last one needed. An attempt that raises (a worker lost) stops
    the schedule: the attempts still running are finished and handed to ``on_result``, then the error is raised.
    """
    results = dict(finished)
    running: dict[Future, int] = {}
    error: BaseException | None = None
    k = 0

    def known_successes(below: int) -> int:
        return sum(1 for i, a in results.items() if i < below and a.success)

    while True:
        while error is None and len(running) < workers and k < cap and known_successes(k) < want:
            if k not in results:
                running[submit(k)] = k
            k += 1
        if not running:
            break
        done, _ = wait(running, return_when=FIRST_COMPLETED)
        for fut in done:
            running.pop(fut)
            try:
                attempt = fut.result()
            except Exception as err:  # a lost worker: start nothing more, keep what the others finish
                error = error or err
                continue
            results[attempt.index] = attempt
            on_result(attempt)
    if error is not None:
        raise error
    counted: list[Attempt] = []
    for i in range(cap):
        if i not in results or sum(a.success for a in counted) >= want:
            break
        counted.append(results[i])
    return counted


_ENV: dict[str, Any] = {}  # a worker's environment, kept while its attempts share a task


def _run_attempt(task_d: dict[str, Any], record_seed: int, attempt: int, max_steps: int,
                 noise: ExecutionNoise | None = None, takeover: Takeover | None = None) -> Attempt:
    from ..env import TaskEnv
    from .rollout import record_attempt

    task = TaskInfo(**task_d)
    env = _ENV.get("env")
    if env is None or env.task != task:
        if env is not None:
            env.close()
        env = _ENV["env"] = TaskEnv(task)
    return record_attempt(env, record_seed, attempt, max_steps, noise, takeover)


def _init_worker() -> None:
    import signal

    from ..headless import prepare_process

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the main process's to handle
    prepare_process()


def mode_counts(attempts: list[Attempt]) -> dict[str, Any]:
    """How often each choice was made: ``first`` (object picked first) and ``yaw_deg`` per object."""
    first: dict[str, int] = {}
    yaws: dict[str, dict[str, int]] = {}
    for a in attempts:
        order = a.choices["order"]
        first[order[0]] = first.get(order[0], 0) + 1
        for obj, yaw in zip(order, a.choices["yaw_deg"]):
            per = yaws.setdefault(obj, {})
            per[str(yaw)] = per.get(str(yaw), 0) + 1
    return {"first": dict(sorted(first.items())), "yaw_deg": {o: dict(sorted(v.items())) for o, v in sorted(yaws.items())}}


def _task_report(task: TaskInfo, cfg: RecordConfig, counted: list[Attempt], kept: list[Attempt],
                 path: Path | None) -> dict[str, Any]:
    successes = sum(a.success for a in counted)
    return {"task": task.name, "suite": task.suite, "task_id": task.task_id, "output": str(path) if path else None,
            "kept": len(kept), "wanted": cfg.demos_per_task, "attempts": len(counted), "successes": successes,
            "success_rate": successes / len(counted) if counted else None,
            "seconds_per_attempt": sum(a.seconds for a in counted) / len(counted) if counted else None,
            "modes_kept": mode_counts(kept), "modes_attempted": mode_counts(counted),
            "per_attempt": [a.summary() for a in counted]}


def record_task(task: TaskInfo, cfg: RecordConfig, pool: ProcessPoolExecutor | None) -> dict[str, Any]:
    """Record one task's demos (or find them recorded); returns its report for ``scripted_metainfo.json``."""
    from .demo_file import demo_path, read_record, write_demo_file

    plan_for(task.name)
    out = demo_path(cfg.out_dir, task)
    ident = attempt_identity(task, cfg)
    record = {**ident, "demos_per_task": cfg.demos_per_task, "max_attempts": cfg.attempt_cap}
    if out.exists():
        old = read_record(out)
        if old != record:
            raise FileExistsError(f"{out}: exists and was recorded with other settings ({old}); not overwriting "
                                  "recorded demos (remove it or choose another --out)")
        log.info("%s: complete already (same settings), not recorded again", out)
        return {"task": task.name, "output": str(out), "resumed": "complete"}
    store = AttemptStore(out.with_name(out.name + ".attempts"), ident)
    finished = store.open()
    if finished:
        log.info("%s: resuming, %d attempts finished", task.name, len(finished))
    max_steps = max_steps_for(task.suite)

    def submit(k: int) -> Future:
        return pool.submit(_run_attempt, asdict(task), cfg.record_seed, k, max_steps, cfg.noise,
                           cfg.takeover)

    def on_result(a: Attempt) -> None:
        store.save(a)
        log.info("%s attempt %d: success=%s, %d steps, %.1f s, %s", task.name, a.index, a.success, a.steps,
                 a.seconds, a.choices)

    counted = collect_attempts(submit, finished, cfg.demos_per_task, cfg.attempt_cap, cfg.workers, on_result)
    kept = [a for a in counted if a.success]
    if kept:
        write_demo_file(out, task, kept, record)
    report = _task_report(task, cfg, counted, kept, out if kept else None)
    store.remove()
    return report


def _write_metainfo(out_dir: Path, cfg: RecordConfig, report: dict[str, Any]) -> None:
    """Merge one task's report into ``scripted_metainfo.json`` (atomically: a crash leaves the previous one)."""
    path = out_dir / METAINFO
    meta = json.loads(path.read_text()) if path.exists() else {"tasks": {}}
    meta["config"] = {**asdict(cfg), "attempt_cap": cfg.attempt_cap}
    if report.get("resumed") != "complete" or report["task"] not in meta["tasks"]:
        meta["tasks"][report["task"]] = report
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(meta, indent=1, default=str))
    os.replace(tmp, path)


def record_demos(cfg: RecordConfig) -> dict[str, Any]:
    """Record every task of ``cfg``; each task's file and report are written as soon as it is complete."""
    from ..cpu_share import threads_per_worker, worker_environment

    chosen = select_tasks(cfg.suite, list(cfg.tasks))
    for t in chosen:  # an unknown task fails before any simulator starts
        plan_for(t.name)
    out_dir = Path(cfg.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    import multiprocessing as mp

    reports = []
    with worker_environment(threads_per_worker(cfg.workers)):
        with ProcessPoolExecutor(cfg.workers, mp_context=mp.get_context("spawn"), initializer=_init_worker) as pool:
            for task in chosen:
                report = record_task(task, cfg, pool)
                _write_metainfo(out_dir, cfg, report)
                reports.append(report)
    short = [r["task"] for r in reports if r.get("kept", cfg.demos_per_task) < cfg.demos_per_task]
    return {"suite": cfg.suite, "files": [{k: r.get(k) for k in ("task", "output", "kept", "attempts", "successes",
                                                                  "success_rate", "resumed")} for r in reports],
            "short": short}
