"""Evaluation jobs end to end: episode lists, shards, resume, results files and the summary."""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Any

from vla_lie_head.utils.lock import PathLock

from .config import EvalJobConfig
from .env import EpisodeSpec
from .identity import check_resume, check_unique_ids, job_identity
from .policies import LoadedPolicy, check_gripper_convention, load_policy, local_identity
from .results import EpisodeWriter, is_crash, latest_by_key, read_records, record_key
from .runner import Job, RunnerOptions, WorkerPool
from .suites import TaskInfo, max_steps_for, select_tasks, split_suite

log = logging.getLogger(__name__)


def parse_shard(text: str | None) -> tuple[int, int]:
    """``"i/n"`` (0 <= i < n) or ``"auto"`` (from ``RANK``/``WORLD_SIZE``, as accelerate/torchrun set)."""
    if text is None or text == "":
        return 0, 1
    if text == "auto":
        return int(os.environ.get("RANK", "0")), int(os.environ.get("WORLD_SIZE", "1"))
    parts = str(text).split("/")
    if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
        raise ValueError(f"shard {text!r}: expected the form i/n with integers, e.g. 0/4, or 'auto'")
    i, n = int(parts[0]), int(parts[1])
    if n < 1:
        raise ValueError(f"shard {text!r}: the shard count must be >= 1")
    if not 0 <= i < n:
        raise ValueError(f"shard {text!r}: the shard index must be in 0..{n - 1} (shards are numbered from 0)")
    return i, n


def shard_slice(items: list[Any], index: int, count: int) -> list[Any]:
    """Contiguous blocks (episodes of one task stay together, so fewer environment builds)."""
    n = len(items)
    lo, hi = (index * n) // count, ((index + 1) * n) // count
    return items[lo:hi]


def parse_video_selection(items: list[str]) -> tuple[int, set[tuple[int, int]]]:
    """``["3"]`` = trials 0..2 of every task; ``["0:5", "2:0"]`` = those (task, trial) pairs."""
    first_n, pairs = 0, set()
    for item in items:
        text = str(item).strip()
        if text.isdigit():
            first_n = max(first_n, int(text))
        elif ":" in text and all(p.isdigit() for p in text.split(":", 1)):
            t, k = text.split(":", 1)
            pairs.add((int(t), int(k)))
        else:
            raise ValueError(f"video episode {text!r}: expected N (first N trials per task) or task:trial")
    return first_n, pairs


def build_specs(cfg: EvalJobConfig, tasks: list[TaskInfo]) -> list[tuple[EpisodeSpec, TaskInfo]]:
    """The full episode list of one policy in a fixed order (suite, task, eval seed, trial); each
    suite keeps its own step limit (a LIBERO-PRO suite its base suite's)."""
    out = []
    for task in tasks:
        max_steps = cfg.max_steps or max_steps_for(task.suite)
        if cfg.trials_per_task > task.num_init_states:
            raise ValueError(
                f"trials_per_task {cfg.trials_per_task}: task {task.name!r} has only {task.num_init_states} initial states"
            )
        for seed in cfg.seeds:
            for trial in range(cfg.trials_per_task):
                out.append((EpisodeSpec(seed, task.suite, task.task_id, trial, max_steps, cfg.noise_seeding), task))
    return out


def episodes_path(out: Path, shard: tuple[int, int]) -> Path:
    i, n = shard
    return out / ("episodes.jsonl" if n == 1 else f"episodes.shard-{i}-of-{n}.jsonl")


def _warn_if_other_dataset(lp: LoadedPolicy, suites: list[str]) -> None:
    """A policy trained on other data (e.g. the synthetic demo set) scores ~0% here; say so up front. Only the
    statistics' name is known here (the data directory's name by default), so the warning says what it saw."""
    stats = getattr(lp.policy, "stats", None)
    name = str(getattr(stats, "name", "") or "")
    for suite in suites:
        base = split_suite(suite)[0]
        if stats is not None and base not in name:
            log.warning("policy %s was trained on a dataset named %r, a name without %r: if that is not %s's "
                        "demonstrations (e.g. the synthetic demo dataset, which says nothing about LIBERO), expect a "
                        "success rate near 0%%", lp.policy_id, name, base, base)


def _jobs_to_run(cfg: EvalJobConfig, lp: LoadedPolicy, all_specs: list, done: dict, out: Path,
                 videos: tuple[int, set]) -> list[Job]:
    """The episodes of ``lp`` not yet recorded (or recorded as crashes, with ``retry_crashed``), with the
    video path of those selected for a video (first eval seed only)."""
    first_n, pairs = videos
    jobs = []
    for spec, task in all_specs:
        old = done.get((lp.policy_id, spec.eval_seed, spec.suite, spec.task_id, spec.trial))
        if old is not None and not (cfg.retry_crashed and is_crash(old)):
            continue
        video = None
        if spec.eval_seed == cfg.seeds[0] and (spec.trial < first_n or (spec.task_id, spec.trial) in pairs):
            name = f"{spec.suite}-task{spec.task_id:02d}-seed{spec.eval_seed}-trial{spec.trial:02d}.mp4"
            video = str(out / "videos" / lp.policy_id / name)
        jobs.append(Job(spec, task, video))
    return jobs


def _check_before_running(cfg: EvalJobConfig, path: Path, existing: list[dict[str, Any]], options: RunnerOptions,
                          max_steps: dict[str, int]) -> None:
    """Refuse, before any episode runs, duplicate policy ids and records made with other settings
    (policies served over ``ws://`` are checked when they connect)."""
    labelled = []
    for entry in cfg.policies:
        ident = local_identity(entry.path, entry.name)
        if ident is not None:
            labelled.append((ident[0], entry.path))
            check_resume(path, ident[0], existing, job_identity(ident[1], options), max_steps)
    check_unique_ids(labelled)


def runner_options(cfg: EvalJobConfig) -> RunnerOptions:
    return RunnerOptions(workers=cfg.workers, resolution=cfg.resolution, gripper_convention=cfg.gripper_convention,
                         proprio_rotation=cfg.proprio_rotation, worker_timeout_s=cfg.worker_timeout_s,
                         batch_wait_s=cfg.batch_wait_s, render_every_step=cfg.render_every_step,
                         policy_batching=cfg.policy_batching, worker_threads=cfg.worker_threads,
                         noise_seeding=cfg.noise_seeding)


def _load_checked(cfg: EvalJobConfig, entry, tasks: list[TaskInfo], loaded: list[tuple[str, str]],
                  resume: tuple) -> LoadedPolicy:
    """Load one policy and refuse it before any episode if its id, identity, gripper convention or tasks disagree
    with the job (``resume``: the episode file, its records, the runner options, the step limits)."""
    path, existing, options, max_steps = resume
    lp: LoadedPolicy = load_policy(entry.path, cfg.device, entry.name, entry.group, entry.training_seed)
    loaded.append((lp.policy_id, entry.path))
    check_unique_ids(loaded)  # a served policy's id is known only now
    check_resume(path, lp.policy_id, existing, job_identity(lp.fingerprint, options), max_steps)
    check_gripper_convention(lp.policy, cfg.gripper_convention, lp.policy_id)
    check_tasks = getattr(lp.policy, "check_tasks", None)
    if check_tasks is not None:  # a policy that knows only some tasks refuses the others up front
        check_tasks([t.name for t in tasks])
    _warn_if_other_dataset(lp, cfg.suites)
    return lp


def evaluate(cfg: EvalJobConfig) -> dict[str, Any]:
    """Run (or resume) every policy of ``cfg``; returns paths and run statistics (``cluster.engine: slurm``:
    as a job array, ``cluster.evaluate_on_cluster``)."""
    if cfg.cluster.on_slurm:
        from .cluster import evaluate_on_cluster

        return evaluate_on_cluster(cfg)
    if not cfg.policies:
        raise ValueError("no policy to evaluate: give --policy DIR|random|zero or a config with 'policies'")
    shard = parse_shard(cfg.shard)
    tasks = [t for suite in cfg.suites for t in select_tasks(suite, cfg.tasks)]
    all_specs = shard_slice(build_specs(cfg, tasks), *shard)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / cfg.episodes_file if cfg.episodes_file else episodes_path(out, shard)
    first_n, pairs = parse_video_selection(cfg.video_episodes)
    options = runner_options(cfg)
    result: dict[str, Any] = {"episodes_file": str(path), "runs": [], "crashes": cfg.crashes}
    lock = PathLock(path.with_name(f".{path.name}.lock"), "evaluation output",
                    f" or give another --out (this one writes {path})")
    max_steps = {suite: cfg.max_steps or max_steps_for(suite) for suite in cfg.suites}
    with lock, EpisodeWriter(path) as writer:
        _check_before_running(cfg, path, writer.existing, options, max_steps)
        known = [r for f in cfg.known_records for r in read_records(f)]  # e.g. a cluster job's merged file
        done = latest_by_key(known + writer.existing)
        pool: WorkerPool | None = None
        loaded: list[tuple[str, str]] = []
        try:
            for entry in cfg.policies:
                lp = _load_checked(cfg, entry, tasks, loaded, (path, writer.existing, options, max_steps))
                jobs = _jobs_to_run(cfg, lp, all_specs, done, out, (first_n, pairs))
                skipped = len(all_specs) - len(jobs)
                log.info("policy %s: %d episodes to run, %d already recorded (%s)", lp.policy_id, len(jobs), skipped, path)
                if not jobs:
                    result["runs"].append({"policy_id": lp.policy_id, "ran": 0, "skipped": skipped})
                    continue
                if pool is None:
                    pool = WorkerPool(options)

                def on_record(rec: dict[str, Any]) -> None:
                    writer.append(rec)
                    done[record_key(rec)] = rec

                stats = pool.run(lp, jobs, on_record, progress=cfg.progress)
                result["runs"].append({"policy_id": lp.policy_id, "ran": len(jobs), "skipped": skipped, **stats.to_dict()})
                del lp
        except KeyboardInterrupt:  # Ctrl-C: the finished episodes are on disk; stop the workers now, not after theirs
            if pool is not None:
                pool.terminate()
                pool = None
            raise
        finally:
            if pool is not None:
                pool.close()
    if cfg.summary:
        from .report import write_report

        stem = "summary" if shard[1] == 1 else f"summary.shard-{shard[0]}-of-{shard[1]}"
        result["summary"] = write_report([path], out, stem=stem, crashes=cfg.crashes)
    return result
