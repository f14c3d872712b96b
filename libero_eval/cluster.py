"""An evaluation job as a Slurm job array (``vla-eval ... --cluster slurm``), through ``submitit``.

The job's episodes (policies x suites x tasks x seeds x trials) are cut into shards: every policy's episode
list (the order of ``build_specs``) into ``cluster.shards`` contiguous slices, exactly as ``--shard i/n`` cuts
it, so shard *k* is one policy on one slice. Array task *k* runs the ordinary harness on it with its own
worker pool (and its own copy of the policy, on its own GPU if it has one) and appends to its own
``episodes.shard-k-of-K.jsonl``, each record fsync'ed as it ends. The command waits,
shows finished / running / failed / pending shards and the episodes recorded, then merges every shard file
(and what ``episodes.jsonl`` already held) into ``episodes.jsonl`` and writes the usual summary.

Resubmitting the same command submits only the shards with episodes missing, and those run only their
missing episodes (the harness's resume): a shard cancelled with ``scancel`` or stopped by its time limit
loses only its episodes in flight. Shards still queued or running from an earlier submission
(``slurm/shards.json``) are watched, not submitted twice. submitit's files and each task's logs are in
``<out>/slurm/<job id>/``.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import re
import time
from pathlib import Path
from typing import Any

from vla_lie_head.cluster.slurm import LOG_DIR, JobState, attach, count_states, job_states, make_executor
from vla_lie_head.utils.config import from_dict, to_dict
from vla_lie_head.utils.lock import PathLock

from .config import EvalJobConfig, PolicyEntry
from .evaluate import build_specs, shard_slice
from .results import combine_records, is_crash, read_records
from .suites import select_tasks

log = logging.getLogger(__name__)
EPISODES_PER_SHARD = 50  # the default shard size: one libero_10 task at OFT's 50 trials
STATE_FILE = "shards.json"
_SHARD_FILE = re.compile(r"^episodes\.shard-(\d+)-of-(\d+)\.jsonl$")


def run_shard(cfg_dict: dict, index: int, count: int, per_policy: int) -> dict:
    """One array task: shard ``index`` of ``count``, i.e. policy ``index // per_policy`` on its episode slice
    ``index % per_policy`` of ``per_policy`` (what a submitit job calls)."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    from .evaluate import evaluate

    out = Path(cfg_dict["out"])
    policy = cfg_dict["policies"][index // per_policy]
    cfg = from_dict(EvalJobConfig, {**cfg_dict, "policies": [policy], "shard": f"{index % per_policy}/{per_policy}",
                                    "episodes_file": shard_file_name(index, count), "summary": False,
                                    "progress": False, "cluster": {},
                                    "known_records": [str(out / "episodes.jsonl")]}, "shard")
    result = evaluate(cfg)
    return {"shard": index, "episodes_file": result["episodes_file"],
            "ran": sum(r.get("ran", 0) for r in result["runs"]),
            "crashes": sum(r.get("crashes", 0) for r in result["runs"])}


def shard_file_name(index: int, count: int) -> str:
    return f"episodes.shard-{index}-of-{count}.jsonl"


def shard_count(cfg: EvalJobConfig, episodes: int, out: Path) -> int:
    """Shards per policy: ``cluster.shards`` (default: one per 50 episodes). The count the shard files on disk
    were made with wins, and a different explicit one is refused (the files would not see each other's)."""
    policies = len(cfg.policies)
    on_disk = {int(m.group(2)) for p in out.glob("episodes.shard-*-of-*.jsonl") if (m := _SHARD_FILE.match(p.name))}
    if len(on_disk) > 1 or any(n % policies for n in on_disk):
        raise ValueError(f"{out} holds shard files of {sorted(on_disk)} shards, not made by this job's "
                         f"{policies} policies; merge them first (vla-report --merge-to) or give another --out")
    wanted = cfg.cluster.shards
    if on_disk:
        have = next(iter(on_disk)) // policies
        if wanted is not None and wanted != have:
            raise ValueError(f"{out} was sharded into {have} per policy; rerun with --shards {have} (or another --out)")
        return have
    return min(episodes, wanted or max(1, math.ceil(episodes / EPISODES_PER_SHARD)))


class ShardPlan:
    """The shards of one job (policy-major: shard k is policy k // n on its slice k % n of the episode list),
    which episodes each holds, and how many of them are recorded."""

    def __init__(self, cfg: EvalJobConfig):
        self.cfg, self.out = cfg, Path(cfg.out)
        tasks = [t for suite in cfg.suites for t in select_tasks(suite, cfg.tasks)]
        specs = [s for s, _ in build_specs(cfg, tasks)]
        self.per_policy = shard_count(cfg, len(specs), self.out)
        self.count = self.per_policy * len(cfg.policies)
        slices = [{(s.eval_seed, s.suite, s.task_id, s.trial) for s in shard_slice(specs, k, self.per_policy)}
                  for k in range(self.per_policy)]
        self.episodes = [slices[k % self.per_policy] for k in range(self.count)]
        self.sources = [_source(cfg.policies[k // self.per_policy].path) for k in range(self.count)]
        self.per_shard = [len(e) for e in self.episodes]
        self.merged = self.out / "episodes.jsonl"

    def shard_file(self, k: int) -> Path:
        return self.out / shard_file_name(k, self.count)

    def recorded(self, k: int, merged: list[dict] | None = None) -> int:
        """Finished episodes of shard ``k``: in its own file (one policy), and in the merged file those of its
        policy (by the path the records name as their source)."""
        merged = read_records(self.merged) if merged is None else merged
        keys = _finished(read_records(self.shard_file(k)), self.cfg.retry_crashed)
        keys |= _finished([r for r in merged if r.get("policy_source") == self.sources[k]], self.cfg.retry_crashed)
        return len(keys & self.episodes[k])

    def missing(self) -> list[int]:
        merged = read_records(self.merged)
        return [k for k in range(self.count) if self.recorded(k, merged) < self.per_shard[k]]


def _source(path: str) -> str:
    """A policy's ``policy_source`` as its records carry it (``load_policy``)."""
    return path if path.startswith(("ws://", "wss://", "oft:")) or path in ("random", "zero", "scripted") \
        else str(Path(path))


def _finished(records: list[dict], retry_crashed: bool) -> set[tuple]:
    return {(r["eval_seed"], r["suite"], r["task_id"], r["trial"])
            for r in records if not (retry_crashed and is_crash(r))}


def evaluate_on_cluster(cfg: EvalJobConfig) -> dict[str, Any]:
    """Submit the missing shards as one array, wait for them, merge, write the summary (see the module doc)."""
    if not cfg.policies:
        raise ValueError("no policy to evaluate: give --policy DIR|random|zero or a config with 'policies'")
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    plan = ShardPlan(cfg)
    lock = PathLock(out / ".episodes.jsonl.lock", "evaluation output",
                    f" or give another --out (this one writes {plan.merged})")
    with lock:
        server = None
        if cfg.cluster.serve_policy and plan.missing():
            cfg, server = _served(cfg)
        try:
            jobs = _submit_missing(cfg, plan)
            if jobs and not cfg.cluster.wait:
                print(f"[cluster] submitted {len(jobs)} shard(s) of {plan.count}: "
                      f"{', '.join(j.job_id for j in jobs)}; logs in {out / LOG_DIR}; rerun the same command to "
                      "collect them", flush=True)
                return {"episodes_file": str(plan.merged), "runs": [], "submitted": [j.job_id for j in jobs]}
            states = _watch(cfg, plan, jobs) if jobs else []
        finally:
            if server is not None:
                from .cluster_server import stop_server

                stop_server(server)
        return _merge_and_report(cfg, plan, states)


def _served(cfg: EvalJobConfig) -> tuple[EvalJobConfig, Any]:
    """Start the policy-server job; the job's policy becomes its ``ws://`` address."""
    from .cluster_server import start_server

    if len(cfg.policies) != 1 or cfg.policies[0].path.startswith(("ws://", "wss://")):
        raise ValueError("cluster.serve_policy serves one policy (a directory or a baseline) per evaluation job")
    entry = cfg.policies[0]
    server, address = start_server(cfg.cluster, entry, cfg.device, Path(cfg.out) / LOG_DIR, Path(cfg.out).name)
    return dataclasses.replace(cfg, policies=[PolicyEntry(path=address)]), server


def _state_path(out: Path) -> Path:
    return out / LOG_DIR / STATE_FILE


def _submit_missing(cfg: EvalJobConfig, plan: ShardPlan) -> list[Any]:
    """Jobs for every shard with missing episodes: those of an earlier submission still in the queue, and a
    new array for the others."""
    todo = plan.missing()
    if not todo:
        return []
    folder = plan.out / LOG_DIR
    saved = json.loads(_state_path(plan.out).read_text()) if _state_path(plan.out).is_file() else {}
    earlier = {int(k): attach(folder, v) for k, v in saved.get("jobs", {}).items()
               if saved.get("count") == plan.count and int(k) in todo}
    alive = {k: j for k, j, s in zip(earlier, earlier.values(), job_states(list(earlier.values())))
             if s.state in ("pending", "running")}
    new = [k for k in todo if k not in alive]
    jobs = dict(alive)
    if new:
        cpus = cfg.workers + 1  # the workers and the policy's process
        ex = make_executor(cfg.cluster, folder, f"vla-eval-{plan.out.name}", cpus_per_task=cpus)
        cfg_dict = {**to_dict(cfg), "cluster": {}}
        submitted = ex.map_array(run_shard, [cfg_dict] * len(new), new, [plan.count] * len(new),
                                 [plan.per_policy] * len(new))
        jobs.update(zip(new, submitted))
        saved_jobs = {**saved.get("jobs", {}), **{str(k): j.job_id for k, j in zip(new, submitted)}}
        folder.mkdir(parents=True, exist_ok=True)
        tmp = _state_path(plan.out).with_suffix(".tmp")
        tmp.write_text(json.dumps({"count": plan.count, "jobs": saved_jobs}, indent=1))
        tmp.replace(_state_path(plan.out))
    print(f"[cluster] {plan.count} shards; {len(todo)} with episodes to run: {len(new)} submitted"
          f"{f' (array {jobs[new[0]].job_id.split(chr(95))[0]})' if new else ''}, {len(alive)} still queued from "
          f"before; logs in {folder}", flush=True)
    return [jobs[k] for k in sorted(jobs)]


def _watch(cfg: EvalJobConfig, plan: ShardPlan, jobs: list[Any]) -> list[JobState]:
    """Poll until no shard is pending or running; a progress bar of the episodes recorded."""
    from tqdm import tqdm

    total = sum(plan.per_shard)
    bar = tqdm(total=total, desc=f"eval on slurm ({plan.count} shards)", unit="ep", dynamic_ncols=True,
               disable=not cfg.progress)
    try:
        while True:
            states = job_states(jobs)
            merged = read_records(plan.merged)
            done = sum(min(plan.recorded(k, merged), plan.per_shard[k]) for k in range(plan.count))
            bar.update(done - bar.n)
            bar.set_postfix_str(f"shards: {count_states(states)}")
            if not any(s.state in ("pending", "running") for s in states):
                return states
            time.sleep(cfg.cluster.poll_s)
    finally:
        bar.close()


def _merge_and_report(cfg: EvalJobConfig, plan: ShardPlan, states: list[JobState]) -> dict[str, Any]:
    """``episodes.jsonl`` = what it held + every shard file (duplicates dropped); then the summary."""
    for s in states:
        if s.state == "failed":
            print(f"[cluster] shard job {s.job_id} failed: {s.detail} (log: {s.log})", flush=True)
    sources = [(str(plan.merged), read_records(plan.merged))]
    sources += [(str(plan.shard_file(k)), read_records(plan.shard_file(k))) for k in range(plan.count)]
    chosen, report = combine_records(sources)
    tmp = plan.merged.with_name(plan.merged.name + ".tmp")
    with tmp.open("w", encoding="utf-8") as fh:
        for rec in chosen.values():
            fh.write(json.dumps(rec, sort_keys=True) + "\n")
    tmp.replace(plan.merged)
    missing = plan.missing()
    result: dict[str, Any] = {"episodes_file": str(plan.merged), "shards": plan.count,
                              "shard_jobs": [s.__dict__ for s in states], "missing_shards": missing,
                              "merge": {"merged": report.merged, "duplicates": report.duplicates,
                                        "conflicts": len(report.conflicts)}, "runs": _runs(chosen.values())}
    if missing:
        left = sum(plan.per_shard[k] - plan.recorded(k) for k in missing)
        print(f"[cluster] {left} episodes in {len(missing)} shard(s) are not recorded yet; rerun the same command "
              "to run only those", flush=True)
    if cfg.summary and chosen:
        from .report import write_report

        result["summary"] = write_report([plan.merged], plan.out)
    return result


def _runs(records) -> list[dict[str, Any]]:
    """Per policy, the counts ``result_lines`` prints (every recorded episode of the job)."""
    by: dict[str, dict[str, Any]] = {}
    for r in records:
        run = by.setdefault(r["policy_id"], {"policy_id": r["policy_id"], "episodes": 0, "crashes": 0,
                                             "successes": 0, "skipped": 0, "wall_s": 0.0})
        run["episodes"] += 1
        run["crashes"] += int(is_crash(r))
        run["successes"] += int(bool(r.get("success")))
        run["wall_s"] += float(r.get("seconds") or 0.0)
    for run in by.values():
        run["ran"] = run["episodes"]
    return list(by.values())
