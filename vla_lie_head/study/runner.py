"""Run the geometry study: tasks x heads x training seeds, each job = train + measure; resumable.

A job writes ``<output_dir>/runs/<task>/<head>-seed<k>.json`` atomically when it has finished; a rerun
skips every job whose file exists with the same configuration key, so a killed study loses at most
the jobs that were running. Jobs run in ``parallel_jobs`` processes with one thread each, or through
another ``JobExecutor`` (``--cluster slurm``: one Slurm array task per run).
"""

from __future__ import annotations

import hashlib
import json
import os
import time
import traceback
from concurrent.futures import ProcessPoolExecutor, as_completed
from collections.abc import Callable
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path

import numpy as np
import torch

from vla_lie_head.heads.registry import HEADS
from vla_lie_head.utils.config import from_dict, to_dict

from .config import StudyConfig
from .evaluate import TEST_SEED, EvalConfig, evaluate_policy, evaluate_truth, make_test_set, sample_metrics
from .exact import delta_exact_samples
from .task_delta import DeltaTask
from .train import TrainConfig, train_run


@dataclass
class StudyJob:
    task: str
    head: str
    seed: int
    path: Path
    key: str

    @property
    def name(self) -> str:
        return f"{self.task}/{self.head}-seed{self.seed}"

    def done(self) -> bool:
        if not self.path.is_file():
            return False
        try:
            return json.loads(self.path.read_text()).get("key") == self.key
        except (OSError, json.JSONDecodeError):
            return False


def effective_configs(cfg: StudyConfig, quick: bool) -> tuple[TrainConfig, EvalConfig, list[int], Path]:
    train, ev = cfg.train, cfg.eval
    if quick:
        train = from_dict(TrainConfig, {**to_dict(train), **cfg.quick.train_overrides}, "study.quick.train_overrides")
        ev = from_dict(EvalConfig, {**to_dict(ev), **cfg.quick.eval_overrides}, "study.quick.eval_overrides")
    out = Path(cfg.output_dir) / ("quick" if quick else "")
    return train, ev, (cfg.quick.seeds if quick else cfg.seeds), out


def head_settings(cfg: StudyConfig, task: str) -> dict:
    """Per-head settings, with the task's score-head overrides (``score_<task>``) merged in."""
    s = {k: dict(v) for k, v in cfg.head_settings.items() if not k.startswith("score_")}
    s.setdefault("score", {}).update(cfg.head_settings.get(f"score_{task}", {}))
    return s


def make_jobs(cfg: StudyConfig, quick: bool) -> tuple[list[StudyJob], list[str]]:
    """The jobs, and a note per head that this checkout does not provide (skipped, reported)."""
    train, ev, seeds, out = effective_configs(cfg, quick)
    missing = [h for h in cfg.heads if h not in HEADS]
    keys = {}
    for task in cfg.tasks:
        blob = json.dumps({"train": to_dict(train), "eval": to_dict(ev), "task": to_dict(getattr(cfg.task_configs, task)),
                           "heads": head_settings(cfg, task)}, sort_keys=True)
        keys[task] = hashlib.sha1(blob.encode()).hexdigest()[:16]
    # seed-major order: a study stopped part-way has the same seeds for every task and head
    jobs = [StudyJob(task, head, seed, out / "runs" / task / f"{head}-seed{seed}.json", keys[task])
            for seed in seeds for task in cfg.tasks for head in cfg.heads if head not in missing]
    notes = [f"head {h!r} is not registered in this checkout (vla_lie_head/heads/registry.py): not run" for h in missing]
    return jobs, notes


def _run_job(cfg_dict: dict, job: StudyJob, quick: bool, runs_dir: str) -> dict:
    """Train and measure one job in a worker process; the JSON is written only when all is done."""
    torch.set_num_threads(1)
    cfg = from_dict(StudyConfig, cfg_dict, "study")
    train, ev, _, _ = effective_configs(cfg, quick)
    task = cfg.task_configs.build(job.task)
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        policy, curve = train_run(task, job.head, job.seed, train, head_settings(cfg, job.task))
        train_s = time.perf_counter() - t0
        metrics = evaluate_policy(policy, task, make_test_set(task, ev), ev, job.seed)
    except Exception as e:  # a failed job is recorded, the others go on
        return {"name": job.name, "status": f"failed: {type(e).__name__}: {e}",
                "traceback": traceback.format_exc(limit=6)}
    weights = Path(runs_dir) / ("quick" if quick else "full") / job.task / f"{job.head}-seed{job.seed}.pt"
    weights.parent.mkdir(parents=True, exist_ok=True)
    torch.save(policy.state_dict(), weights)
    res = {"task": job.task, "head": job.head, "seed": job.seed, "key": job.key, "curve": curve,
           "metrics": metrics, "train_seconds": train_s, "total_seconds": time.perf_counter() - t0,
           "cpu_seconds": time.process_time() - c0,
           "num_parameters": sum(p.numel() for p in policy.parameters())}
    job.path.parent.mkdir(parents=True, exist_ok=True)
    tmp = job.path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(res, indent=1))
    tmp.replace(job.path)
    return {"name": job.name, "status": "ok", "seconds": res["total_seconds"]}


# An executor runs ``fn(*call)`` for every call and reports each as it ends: ``on_end(i, result, error)``
# (a local process pool here; a Slurm job array: vla_lie_head.cluster.jobs.slurm_executor).
JobExecutor = Callable[[Callable[..., dict], list[tuple], Callable[[int, dict | None, str | None], None]], None]


def local_pool(parallel_jobs: int) -> JobExecutor:
    """``parallel_jobs`` spawned processes on this machine, one thread each."""
    def run(fn, calls, on_end) -> None:
        env_threads = os.environ.get("OMP_NUM_THREADS")
        os.environ["OMP_NUM_THREADS"] = "1"  # the workers inherit it
        try:
            with ProcessPoolExecutor(max_workers=parallel_jobs, mp_context=get_context("spawn")) as pool:
                futures = {pool.submit(fn, *c): i for i, c in enumerate(calls)}
                for fut in as_completed(futures):
                    on_end(futures[fut], fut.result(), None)
        finally:
            if env_threads is None:
                os.environ.pop("OMP_NUM_THREADS", None)
            else:
                os.environ["OMP_NUM_THREADS"] = env_threads
    return run


def run_jobs(cfg: StudyConfig, jobs: list[StudyJob], quick: bool, progress=print,
             executor: JobExecutor | None = None) -> list[dict]:
    todo = [j for j in jobs if not j.done()]
    where = f"{cfg.parallel_jobs} at a time" if executor is None else "on the cluster"
    progress(f"study: {len(jobs) - len(todo)} of {len(jobs)} runs already done, {len(todo)} to run, {where}")
    if not todo:
        return []
    cfg_dict = to_dict(cfg)
    results = []

    def on_end(i: int, res: dict | None, error: str | None) -> None:
        res = res if res is not None else {"name": todo[i].name, "status": f"failed: {error}"}
        extra = f" ({res['seconds']:.0f} s)" if "seconds" in res else ""
        progress(f"  [{len(results) + 1}/{len(todo)}] {res['name']}: {res['status']}{extra}")
        results.append(res)

    run = executor or local_pool(cfg.parallel_jobs)
    run(_run_job, [(cfg_dict, j, quick, cfg.runs_dir) for j in todo], on_end)
    return results


def truth_references(cfg: StudyConfig, quick: bool) -> dict[str, dict]:
    """Per task: the metrics of the truth itself (an independent draw scored by the same code); for ``delta``
    also ``exact_sampler``: the score heads' sampler with the exact denoiser (:mod:`.exact`), its floor."""
    train, ev, _, _ = effective_configs(cfg, quick)
    out = {}
    for name in cfg.tasks:
        task = cfg.task_configs.build(name)
        test = make_test_set(task, ev)
        out[name] = evaluate_truth(task, test, ev)
        if isinstance(task, DeltaTask):
            out[name]["exact_sampler"] = _exact_sampler_metrics(cfg, task, test, train, ev)
    return out


def _exact_sampler_metrics(cfg: StudyConfig, task: DeltaTask, test, train: TrainConfig, ev: EvalConfig) -> dict:
    """The study's score settings (sigma range, prior, K) with the exact denoiser; statistics as seed 0's."""
    score = head_settings(cfg, task.name)["score"]
    rng = np.random.default_rng(cfg.seeds[0] if cfg.seeds else 0)  # the pool and statistics of train_run
    pool = task.draw_scenes(train.pool_scenes, rng)
    prior = task.sample_truth(pool, 1, rng)[:, 0] if score.get("prior", "standard") == "data" else None
    kw = dict(sigma_min=score.get("sigma_min", 0.002), sigma_max=score.get("sigma_max", 1.0),
              num_steps=ev.num_inference_steps, prior_actions=prior, seed=TEST_SEED)
    res = sample_metrics(task, test, delta_exact_samples(task, test.scenes, ev.num_samples, eta=0.0, **kw))
    res["stochastic"] = sample_metrics(task, test, delta_exact_samples(task, test.scenes, ev.num_samples,
                                                                       eta=1.0, **kw))
    return res


def load_results(jobs: list[StudyJob]) -> list[dict]:
    return [json.loads(j.path.read_text()) for j in jobs if j.done()]


def run_study(cfg: StudyConfig, quick: bool = False, progress=print, executor: JobExecutor | None = None) -> Path:
    """Everything: the jobs (``executor``: where they run, default a local pool), the truth references, the
    report (results/ and docs)."""
    from .report import write_study_report

    t0 = time.perf_counter()
    jobs, notes = make_jobs(cfg, quick)
    notes = list(cfg.report_notes) + notes
    for n in notes:
        progress(f"note: {n}")
    if cfg.report_only:
        progress("report_only: no runs started; reporting the finished ones")
    ran = [] if cfg.report_only else run_jobs(cfg, jobs, quick, progress, executor)
    failures = [r for r in ran if r["status"] != "ok"]
    missing_runs = [j.name for j in jobs if not j.done()]
    if missing_runs:
        notes.append(f"{len(missing_runs)} of {len(jobs)} runs are not finished and not in the tables: "
                     + ", ".join(missing_runs))
    for r in failures:
        notes.append(f"{r['name']} {r['status']}")
    truth = truth_references(cfg, quick)
    wall = time.perf_counter() - t0
    return write_study_report(cfg, quick, load_results(jobs), truth, notes, wall, progress)


__all__ = ["JobExecutor", "StudyJob", "local_pool", "make_jobs", "run_jobs", "run_study", "truth_references"]
