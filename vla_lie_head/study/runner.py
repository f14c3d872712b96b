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
from .floors import floor_samples, median_floor
from .model import StatePolicy
from .probe import mode_probe
from .task_delta import DeltaTask
from .train import TrainConfig, train_run


RUNNER_ONLY = ("ensemble_seeds",)  # TrainConfig fields that say how runs are scheduled, not what a run is


@dataclass
class StudyJob:
    task: str
    head: str
    seed: int
    path: Path
    key: str
    variant: str | None = None  # an ablation variant (study.ablation.variants), None: the study's settings

    @property
    def name(self) -> str:
        return f"{self.task}/{self.head}{'-' + self.variant if self.variant else ''}-seed{self.seed}"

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


def head_settings(cfg: StudyConfig, task: str, variant: str | None = None) -> dict:
    """Per-head settings, with the task's score-head overrides (``score_<task>``) and an ablation variant's
    fields merged in."""
    s = {k: dict(v) for k, v in cfg.head_settings.items() if not k.startswith("score_")}
    s.setdefault("score", {}).update(cfg.head_settings.get(f"score_{task}", {}))
    if variant is not None:
        s["score"].update(cfg.ablation.variants[variant])
    if cfg.sampler_rule is not None:  # the score heads' sigma_max and prior, by one rule (sampler_rule.py)
        s["sampler_rule"] = to_dict(cfg.sampler_rule)
    return s


def make_jobs(cfg: StudyConfig, quick: bool) -> tuple[list[StudyJob], list[str]]:
    """The jobs, and a note per head that this checkout does not provide (skipped, reported)."""
    train, ev, seeds, out = effective_configs(cfg, quick)
    missing = [h for h in cfg.heads if h not in HEADS]

    def key(task: str, variant: str | None = None) -> str:
        run_train = {k: v for k, v in to_dict(train).items() if k not in RUNNER_ONLY}
        blob = json.dumps({"train": run_train, "eval": to_dict(ev), "task": to_dict(getattr(cfg.task_configs, task)),
                           "heads": head_settings(cfg, task, variant)}, sort_keys=True)
        return hashlib.sha1(blob.encode()).hexdigest()[:16]

    keys = {task: key(task) for task in cfg.tasks}
    # seed-major order: a study stopped part-way has the same seeds for every task and head
    jobs = [StudyJob(task, head, seed, out / "runs" / task / f"{head}-seed{seed}.json", keys[task])
            for seed in seeds for task in cfg.tasks for head in cfg.heads if head not in missing]
    jobs += ablation_jobs(cfg, quick, out, key)
    notes = [f"head {h!r} is not registered in this checkout (vla_lie_head/heads/registry.py): not run" for h in missing]
    return jobs, notes


def ablation_seeds(cfg: StudyConfig, quick: bool) -> list[int]:
    """The ablation's seeds (in ``--quick``, those of its seeds that the quick study runs, else its first two)."""
    ab = cfg.ablation
    if ab is None:
        return []
    if not quick:
        return list(ab.seeds)
    return [s for s in ab.seeds if s in cfg.quick.seeds] or cfg.quick.seeds[:2]


def ablation_jobs(cfg: StudyConfig, quick: bool, out: Path, key) -> list[StudyJob]:
    """One job per (variant, task, head, seed) of ``study.ablation``, except the variant equal to the study's."""
    ab = cfg.ablation
    if ab is None:
        return []
    jobs = []
    for seed in ablation_seeds(cfg, quick):
        for task in [t for t in ab.tasks if t in cfg.tasks]:  # the study's own tasks and heads only
            for variant in ab.variants:
                if variant == ab.same_as_study:
                    continue
                for head in [h for h in ab.variant_heads.get(variant, ab.heads) if h in cfg.heads]:
                    path = out / "ablation" / task / f"{head}-{variant}-seed{seed}.json"
                    jobs.append(StudyJob(task, head, seed, path, key(task, variant), variant))
    return jobs


def _run_job(cfg_dict: dict, job: StudyJob, quick: bool, runs_dir: str) -> dict:
    """Train and measure one job in a worker process; the JSON is written only when all is done."""
    torch.set_num_threads(1)
    cfg = from_dict(StudyConfig, cfg_dict, "study")
    train, ev, _, _ = effective_configs(cfg, quick)
    task = cfg.task_configs.build(job.task)
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        policy, curve = train_run(task, job.head, job.seed, train, head_settings(cfg, job.task, job.variant))
        train_s = time.perf_counter() - t0
        metrics = measure_run(policy, task, make_test_set(task, ev), ev, job)
    except Exception as e:  # a failed job is recorded, the others go on
        return {"name": job.name, "status": f"failed: {type(e).__name__}: {e}",
                "traceback": traceback.format_exc(limit=6)}
    res = write_run(job, policy, curve, metrics, quick, runs_dir, train_seconds=train_s,
                    total_seconds=time.perf_counter() - t0, cpu_seconds=time.process_time() - c0)
    return {"name": job.name, "status": "ok", "seconds": res["total_seconds"]}


def measure_run(policy, task, test, ev, job: StudyJob) -> dict:
    """Every metric of one trained run (the solo and the ensemble paths alike)."""
    metrics = evaluate_policy(policy, task, test, ev, job.seed)
    if job.task == "delta":  # does the conditioning carry the modes? (issue 20, item 4)
        metrics["probe"] = mode_probe(policy, task, job.seed)
    return metrics


def write_run(job: StudyJob, policy, curve: list[dict], metrics: dict, quick: bool, runs_dir: str,
              **costs) -> dict:
    """The run's weights (runs_dir) and its result file (atomic: written only when all is done)."""
    weights = Path(runs_dir) / ("quick" if quick else "full") / job.task / (job.path.stem + ".pt")
    weights.parent.mkdir(parents=True, exist_ok=True)
    torch.save(policy.state_dict(), weights)
    res = {"task": job.task, "head": job.head, "seed": job.seed, "key": job.key, "variant": job.variant,
           "sampler_settings": getattr(policy, "sampler_settings", {}), "curve": curve,
           "metrics": metrics, **costs, "num_parameters": sum(p.numel() for p in policy.parameters())}
    job.path.parent.mkdir(parents=True, exist_ok=True)
    tmp = job.path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(res, indent=1))
    tmp.replace(job.path)
    return res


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

    ensembles = effective_configs(cfg, quick)[0].ensemble_seeds
    if ensembles:  # one task x head x variant's seeds per call (study/ensemble_runner.py)
        from .ensemble_runner import group_jobs, run_ensemble_job
        groups = group_jobs(todo)
        fn, calls = run_ensemble_job, [(cfg_dict, g, quick, cfg.runs_dir) for g in groups]
    else:
        groups = [[j] for j in todo]
        fn, calls = _run_job, [(cfg_dict, j, quick, cfg.runs_dir) for j in todo]

    def on_end(i: int, res, error: str | None) -> None:
        outs = res if isinstance(res, list) else [res]
        if res is None:  # the call itself died (a cluster task killed, say): each of its runs failed
            outs = [{"name": j.name, "status": f"failed: {error}"} for j in groups[i]]
        for out in outs:
            extra = f" ({out['seconds']:.0f} s)" if "seconds" in out else ""
            progress(f"  [{len(results) + 1}/{len(todo)}] {out['name']}: {out['status']}{extra}")
            results.append(out)

    run = executor or local_pool(cfg.parallel_jobs)
    run(fn, calls, on_end)
    return results


def truth_references(cfg: StudyConfig, quick: bool, progress=print) -> dict[str, dict]:
    """Per task: the metrics of the truth itself (an independent draw scored by the same code); ``floors``: per
    head, its own sampler driven by the empirical-exact denoiser (:mod:`.floors`; cached in ``floors.json``);
    for ``delta`` also ``exact_sampler``: the euclidean sampler with delta's closed-form denoiser (:mod:`.exact`)."""
    train, ev, _, out_dir = effective_configs(cfg, quick)
    cache = FloorCache(out_dir / "floors.json")
    out = {}
    for name in cfg.tasks:
        task = cfg.task_configs.build(name)
        test = make_test_set(task, ev)
        out[name] = evaluate_truth(task, test, ev)
        out[name]["floors"] = {head: cache.get(floor_key(cfg, quick, name, head),
                                               lambda h=head: _floor_metrics(cfg, quick, task, test, h, progress))
                               for head in cfg.heads if head in HEADS}
        if isinstance(task, DeltaTask):
            out[name]["exact_sampler"] = _exact_sampler_metrics(cfg, task, test, train, ev)
    cache.save()
    return out


def floor_key(cfg: StudyConfig, quick: bool, task: str, head: str) -> str:
    train, ev, seeds, _ = effective_configs(cfg, quick)
    blob = json.dumps({"task": to_dict(getattr(cfg.task_configs, task)), "head": head, "bank": cfg.floor_bank,
                       "rule_reference": "fixed-draw-v1",  # the sampler rule's stds (sampler_rule.reference_states)
                       "pool": train.pool_scenes, "seed": seeds[0], "eval": to_dict(ev),
                       "settings": head_settings(cfg, task)}, sort_keys=True)
    return f"{task}/{head}/" + hashlib.sha1(blob.encode()).hexdigest()[:16]


class FloorCache:
    """``floors.json``: the floors are minutes of sampling and change only with their settings (the key)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            self.data = json.loads(path.read_text()) if path.is_file() else {}
        except (OSError, json.JSONDecodeError):
            self.data = {}
        self.used: dict = {}

    def get(self, key: str, compute) -> dict:
        if key not in self.data:
            self.data[key] = compute()
            self.used[key] = self.data[key]
            self.save(keep_unused=True)  # a floor is minutes of work: kept the moment it exists
        self.used[key] = self.data[key]
        return self.data[key]

    def save(self, keep_unused: bool = False) -> None:
        """Write the floors used by this report (``keep_unused``: and every other one still in the file)."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        data = {**self.data, **self.used} if keep_unused else self.used
        text = json.dumps(dict(sorted(data.items())), indent=1, sort_keys=True)
        if not self.path.is_file() or self.path.read_text() != text:
            tmp = self.path.with_suffix(".json.tmp")
            tmp.write_text(text)
            tmp.replace(self.path)


def untrained_policy(cfg: StudyConfig, train: TrainConfig, seed: int, task, head: str):
    """(the policy ``train_run`` builds for ``seed`` before its first step, its training targets): the sampler
    settings, statistics and prior bank a floor or the exact row must share with that run."""
    rng = np.random.default_rng(seed)  # the pool and training targets of train_run
    pool = task.draw_scenes(train.pool_scenes, rng)
    actions = task.sample_truth(pool, 1, rng)[:, 0]
    policy = StatePolicy(task, head, pool.obs, actions.astype(np.float32), train.encoder, head_settings(cfg, task.name))
    return policy, actions


def _floor_metrics(cfg: StudyConfig, quick: bool, task, test, head: str, progress) -> dict:
    """A head's floor on ``task``: its sampler settings as seed 0's run has them (statistics, sigma rule, prior
    bank), with the empirical-exact denoiser on ``floor_bank`` truth samples per test observation."""
    train, ev, seeds, _ = effective_configs(cfg, quick)
    t0 = time.perf_counter()
    bank = task.sample_truth(test.scenes, cfg.floor_bank, np.random.default_rng(TEST_SEED + 77))
    if head == "l1":
        res = sample_metrics(task, test, median_floor(bank, ev.num_samples))
    else:
        policy, _ = untrained_policy(cfg, train, seeds[0], task, head)
        sh = policy.head
        prior = {"data": {"prior_mean": sh.twist_mean, "prior_std": sh.twist_std},
                 "marginal": {"prior_bank": getattr(sh, "prior_bank", None)}}.get(sh.cfg.prior, {})
        kw = dict(num_steps=ev.num_inference_steps, prior=prior, grip=task.grip, seed=TEST_SEED)
        res = sample_metrics(task, test, floor_samples(sh.geometry, sh.schedule, bank, sh.cfg.target,
                                                      ev.num_samples, eta=0.0, **kw))
        res["stochastic"] = sample_metrics(task, test, floor_samples(sh.geometry, sh.schedule, bank, sh.cfg.target,
                                                                     ev.num_samples, eta=1.0, **kw))
        res["sampler_settings"] = policy.sampler_settings
    progress(f"  floor {task.name}/{head}: energy distance {res['energy_distance']:.4f} "
             f"({time.perf_counter() - t0:.0f} s)")
    return res


def _exact_sampler_metrics(cfg: StudyConfig, task: DeltaTask, test, train: TrainConfig, ev: EvalConfig) -> dict:
    """The euclidean head's sampler settings as seed 0's run has them (sigma rule, prior) with delta's closed-form
    denoiser: a check of the empirical-exact floor of the same geometry."""
    policy, actions = untrained_policy(cfg, train, cfg.seeds[0], task, "euclidean")
    sh = policy.head
    prior = {"prior_bank": sh.prior_bank} if sh.cfg.prior == "marginal" else (
        {"prior_actions": actions} if sh.cfg.prior == "data" else {})
    kw = dict(sigma_min=sh.schedule.sigma_min, sigma_max=sh.schedule.sigma_max,
              num_steps=ev.num_inference_steps, seed=TEST_SEED, **prior)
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
    notes = ([] if quick else list(cfg.report_notes)) + notes  # the full study's notes are not the quick run's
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
    truth = truth_references(cfg, quick, progress)
    wall = time.perf_counter() - t0
    return write_study_report(cfg, quick, load_results(jobs), truth, notes, wall, progress,
                              ablation_seeds=ablation_seeds(cfg, quick))


__all__ = ["JobExecutor", "StudyJob", "local_pool", "make_jobs", "run_jobs", "run_study", "truth_references"]
