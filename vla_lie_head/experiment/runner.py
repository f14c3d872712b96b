"""Run an experiment plan: training jobs in parallel processes, then the analyses; resumable.

A finished training run (its policy directory exists) is never run again, and a finished policy
measurement (``<output>/runs/<name>.json``) is never recomputed, so an interrupted experiment
continues where it stopped. A failed job is recorded with its log and the others go on.
"""

from __future__ import annotations

import json
import logging
import os
import platform
import subprocess
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

import torch

from vla_lie_head.analysis.metrics import frame_covariance
from vla_lie_head.geometry import build_geometry, se3_exp
from vla_lie_head.policy_dir import weights_path
from vla_lie_head.training import build_train_config, read_metrics
from vla_lie_head.utils.config import to_dict

from .config import ExperimentConfig
from .plan import ExperimentPlan, TrainJob, check_inputs, make_plan

log = logging.getLogger(__name__)
REPO_ROOT = Path(__file__).resolve().parents[2]


def _run_train_job(job: TrainJob, threads: int) -> dict:
    if job.done():
        return {"name": job.name, "status": "done-before", "seconds": 0.0}
    job.run_dir.parent.mkdir(parents=True, exist_ok=True)
    cmd = list(job.command)
    resumed = (job.run_dir / "checkpoints").is_dir() and any((job.run_dir / "checkpoints").iterdir())
    if resumed:
        cmd.append("--resume")  # an interrupted run continues from its last checkpoint
    env = {**os.environ, "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}
    log_path = job.run_dir.with_suffix(".log")
    t0 = time.perf_counter()
    with log_path.open("w") as fh:
        proc = subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT, env=env, cwd=REPO_ROOT)
    seconds = time.perf_counter() - t0
    status = "ok" if proc.returncode == 0 and job.done() else f"failed (exit {proc.returncode}, log {log_path})"
    return {"name": job.name, "status": status, "seconds": seconds, "threads": threads, "resumed": resumed}


def run_training(plan: ExperimentPlan, progress=print, on_result=None) -> list[dict]:
    """All training jobs, ``parallel_jobs`` at a time, each with its share of the cores; ``on_result`` sees each
    job's result as soon as it ends (a ledger written then survives a crash of the jobs still running)."""
    workers = max(1, plan.config.parallel_jobs)
    threads = max(1, (os.cpu_count() or 1) // workers)
    todo = [j for j in plan.train_jobs if not j.done()]
    progress(f"training: {len(plan.train_jobs) - len(todo)} of {len(plan.train_jobs)} runs already done, "
             f"{len(todo)} to run, {workers} at a time")
    results = []
    with ThreadPoolExecutor(max_workers=workers) as pool:
        futures = [pool.submit(_run_train_job, j, threads) for j in plan.train_jobs]
        for future in as_completed(futures):
            res = future.result()
            progress(f"  {res['name']}: {res['status']} ({res['seconds']:.0f} s)")
            if on_result is not None:
                on_result(res)
            results.append(res)
    order = {j.name: i for i, j in enumerate(plan.train_jobs)}
    return sorted(results, key=lambda r: order[r["name"]])


def _training_cost(run_dir: Path) -> dict:
    rows = [r for r in read_metrics(run_dir) if r.get("split") == "train"]
    keys = ("samples_per_s", "samples_per_sec", "throughput")
    rates = [float(r[k]) for r in rows for k in keys if k in r]
    vals = [r for r in read_metrics(run_dir) if r.get("split") == "val"]
    out = {"train_samples_per_s": sum(rates) / len(rates) if rates else None}
    if vals:
        out["val_first"], out["val_last"] = vals[0], vals[-1]
    return out


def measure_policies(plan: ExperimentPlan, progress=print) -> dict[str, dict]:
    """Per trained policy: the held-out analyses (cached as JSON per run)."""
    from vla_lie_head.policy import VLAPolicy

    from .synthetic_eval import ensure_test_dataset, evaluate_policy, load_test_set

    syn = plan.config.synthetic
    train_cfg = build_train_config(syn.train_config, head=plan.config.heads[0])
    test_dir = ensure_test_dataset(syn, train_cfg.data.data_dir)
    out_dir = plan.output_dir / "runs"
    out_dir.mkdir(parents=True, exist_ok=True)
    measured, test = {}, None
    for job in plan.train_jobs:
        path = out_dir / f"{job.name}.json"
        if not job.done():
            progress(f"  {job.name}: no policy (training failed or missing), skipped")
            continue
        stamp = weights_path(job.policy_dir).stat().st_mtime
        key = json.dumps({"quick": plan.quick, **to_dict(syn)}, sort_keys=True)  # what the numbers depend on
        if path.is_file():
            cached = json.loads(path.read_text())
            if cached.get("policy_mtime") == stamp and cached.get("measure_key") == key:
                measured[job.name] = cached
                continue
        t0 = time.perf_counter()
        policy = VLAPolicy.from_pretrained(job.policy_dir)
        if test is None:
            test = load_test_set(test_dir, policy, syn.quick_max_test_samples if plan.quick else syn.max_test_samples)
        res = evaluate_policy(policy, test, syn, quick=plan.quick)
        res.update(name=job.name, seed=job.seed, policy_mtime=stamp, measure_key=key,
                   training=_training_cost(job.run_dir))
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(res, indent=1))
        tmp.replace(path)
        measured[job.name] = res
        progress(f"  {job.name}: measured in {time.perf_counter() - t0:.0f} s "
                 f"(rotation error {res['action_error']['rotation_error_deg_mean']:.2f} deg)")
    return measured


def measure_frame_covariance(plan: ExperimentPlan, actions: torch.Tensor) -> dict:
    """The identity over the data's twists, for each geometry and noise level (no trained model)."""
    g = torch.Generator().manual_seed(0)
    twists = build_geometry("lie").action_to_twist(actions.reshape(-1, 7).double())
    z = torch.randn(twists.shape, generator=g, dtype=torch.float64)
    frames = se3_exp(torch.cat([torch.randn(twists.shape[0], 3, generator=g, dtype=torch.float64),
                                torch.randn(twists.shape[0], 3, generator=g, dtype=torch.float64) * 0.5], -1))
    out = {}
    for name in ("euclidean", "lie"):
        geo = build_geometry(name)
        out[name] = [{"sigma": s, **frame_covariance(geo, twists, z, s, frames)} for s in plan.config.synthetic.frame_sigmas]
    return out


def machine_description() -> dict:
    return {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
            "cpu_count": os.cpu_count(), "python": platform.python_version(), "torch": torch.__version__}


def _run_study_mode(cfg: ExperimentConfig, quick: bool, dry_run: bool, progress) -> Path | None:
    """Mode "study": the geometry study of vla_lie_head/study (tasks with a known true distribution)."""
    from vla_lie_head.study.config import load_study_config
    from vla_lie_head.study.runner import make_jobs, run_study

    if not Path(cfg.study_config).is_file():
        raise FileNotFoundError(f"study_config: {cfg.study_config} not found")
    study = load_study_config(cfg.study_config, updates=cfg.study)
    if dry_run:
        jobs, notes = make_jobs(study, quick)
        progress(f"geometry study {study.name!r}{' (quick)' if quick else ''}: {len(jobs)} runs "
                 f"(tasks {study.tasks} x heads x seeds), each trained and measured in one process")
        progress("\n".join(f"  [{'done' if j.done() else 'to run'}] {j.name}" for j in jobs))
        progress("\n".join(f"note: {n}" for n in notes) or "all heads available")
        return None
    torch.set_num_threads(1)
    executor = None
    if cfg.cluster.on_slurm:  # one Slurm array task per run; logs in the study's output directory
        from vla_lie_head.cluster.jobs import slurm_executor
        from vla_lie_head.study.runner import effective_configs

        folder = effective_configs(study, quick)[3] / "slurm"
        executor = slurm_executor(cfg.cluster, folder, "vla-study", say=progress)
    return run_study(study, quick=quick, progress=progress, executor=executor)


def run_experiment(cfg: ExperimentConfig, quick: bool = False, dry_run: bool = False, progress=print) -> Path | None:
    if cfg.mode == "study":
        return _run_study_mode(cfg, quick, dry_run, progress)
    plan = make_plan(cfg, quick)
    if dry_run:
        progress(plan.describe())
        check_inputs(cfg)
        progress("\ninputs found; run without --dry-run to start")
        return None
    check_inputs(cfg)
    t0 = time.perf_counter()
    if cfg.mode == "libero_long":
        return _run_libero(plan, progress)
    if cfg.mode == "libero_closed_loop":
        from .closed_loop import run_closed_loop

        return run_closed_loop(plan, progress)
    train_cfg = build_train_config(cfg.synthetic.train_config, head=cfg.heads[0])
    from vla_lie_head.data import ensure_demo_dataset

    # tiny models gain nothing from intra-op threads, and a thread pool on a busy machine makes
    # latencies noisy by 10x: measure with one thread, as the training processes run
    torch.set_num_threads(1)
    ensure_demo_dataset(train_cfg.data.data_dir)  # once, before parallel jobs would race to make it
    training = run_training(plan, progress)
    progress("measuring every policy on the held-out split")
    measured = measure_policies(plan, progress)
    from .report import write_report
    from .synthetic_eval import ensure_test_dataset, load_test_set

    frame = None
    if measured:
        from vla_lie_head.policy import VLAPolicy

        any_job = next(j for j in plan.train_jobs if j.name in measured)
        test = load_test_set(ensure_test_dataset(cfg.synthetic, train_cfg.data.data_dir),
                             VLAPolicy.from_pretrained(any_job.policy_dir), cfg.synthetic.max_test_samples)
        actions = torch.stack([test.dataset[i]["actions"] for i in test.indices])
        frame = measure_frame_covariance(plan, actions)
    wall = time.perf_counter() - t0
    return write_report(plan, training, measured, frame, machine_description(), wall, progress)


def _run_libero(plan: ExperimentPlan, progress) -> Path:
    """On a GPU machine: the training jobs one after another, then the evaluations, then the report."""
    for job in plan.train_jobs:
        if job.done():
            progress(f"{job.name}: trained before")
            continue
        progress(f"{job.name}: {' '.join(job.command)}")
        cmd = job.command + (["--resume"] if (job.run_dir / "checkpoints").is_dir() else [])
        subprocess.run(cmd, check=True, cwd=REPO_ROOT)
    for ev in plan.eval_jobs:
        progress(f"{ev.name}: {' '.join(ev.command)}")
        subprocess.run(ev.command, check=True, cwd=REPO_ROOT)  # the harness itself resumes episode by episode
    if plan.report_command:
        subprocess.run(plan.report_command, check=True, cwd=REPO_ROOT)
    return plan.output_dir
