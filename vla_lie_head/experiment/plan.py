"""Which jobs an experiment consists of: training runs, evaluations, and what each leaves behind.

Planning is pure (no training, no simulator), so ``--dry-run`` can show a cluster-sized study on a
laptop and the tests can check it.
"""

from __future__ import annotations

import shlex
import sys
from dataclasses import dataclass, field
from pathlib import Path

from vla_lie_head import policy_dir as policy_dir_files

from .config import ExperimentConfig

POLICY_SUBDIR = "policy"


@dataclass
class TrainJob:
    head: str
    seed: int
    run_dir: Path
    command: list[str]
    task: str | None = None  # mode libero_closed_loop: one policy per task ("t<id>")

    @property
    def name(self) -> str:
        return f"{self.task}-{self.head}-seed{self.seed}" if self.task else f"{self.head}-seed{self.seed}"

    @property
    def policy_dir(self) -> Path:
        return self.run_dir / POLICY_SUBDIR

    def done(self) -> bool:
        return policy_dir_files.is_policy_dir(self.policy_dir)


@dataclass
class EvalJob:
    name: str
    policy_dir: Path
    episodes: int
    out_dir: Path
    command: list[str]


@dataclass
class ExperimentPlan:
    config: ExperimentConfig
    quick: bool
    train_jobs: list[TrainJob]
    eval_jobs: list[EvalJob]
    output_dir: Path
    outputs: list[str] = field(default_factory=list)
    report_command: list[str] | None = None
    grid: dict[str, Path] = field(default_factory=dict)  # closed loop: every cell's episodes file, run or not
    grid_jobs: list[TrainJob] = field(default_factory=list)  # closed loop: every cell's training, this block's or not

    def describe(self) -> str:
        """Human-readable plan: every command that would run, in order, and the expected outputs."""
        lines = [f"experiment {self.config.name!r} ({self.config.mode}{', quick' if self.quick else ''}): "
                 f"{len(self.config.heads)} heads x {len(self.seeds)} training seeds"]
        if self.grid and len(self.grid) > len(self.train_jobs):
            lines.append(f"this command runs one block: {len(self.train_jobs)} of the grid's {len(self.grid)} cells")
        lines.append(f"\n{len(self.train_jobs)} training jobs:")
        for j in self.train_jobs:
            state = "done" if j.done() else "to run"
            lines.append(f"  [{state}] {j.name}: {shlex.join(j.command)}")
        if self.eval_jobs:
            total = sum(j.episodes for j in self.eval_jobs)
            lines.append(f"\n{len(self.eval_jobs)} evaluation jobs ({total} episodes in all):")
            for j in self.eval_jobs:
                lines.append(f"  {j.name}: {j.episodes} episodes: {shlex.join(j.command)}")
        else:
            lines.append("\nevaluation: every policy on the held-out synthetic split (in-process)")
        if self.report_command:
            lines.append(f"\nreport: {shlex.join(self.report_command)}")
        lines.append("\nexpected outputs:")
        lines += [f"  {o}" for o in self.outputs]
        return "\n".join(lines)

    @property
    def seeds(self) -> list[int]:
        return sorted({j.seed for j in self.train_jobs})


def _synthetic_plan(cfg: ExperimentConfig, quick: bool) -> ExperimentPlan:
    syn = cfg.synthetic
    seeds = syn.quick_seeds if quick else cfg.seeds
    runs = Path(cfg.runs_dir) / ("quick" if quick else "full")
    out = Path(cfg.output_dir) / ("quick" if quick else "")
    overrides = list(syn.train_overrides) + (list(syn.quick_overrides) if quick else [])
    jobs = []
    for head in cfg.heads:
        for seed in seeds:
            run_dir = runs / f"{head}-seed{seed}"
            cmd = [sys.executable, "scripts/finetune.py", "--config", syn.train_config, "--head", head,
                   "--seed", str(seed), "--run-dir", str(run_dir), "--set", "run.progress_bar=false", *overrides]
            jobs.append(TrainJob(head, seed, run_dir, cmd))
    outputs = [str(out / n) for n in ("experiment.json", "summary.md", "action_error_per_step.png",
                                      "lookahead_jitter.png", "speed_quality.png", "mode_coverage.png",
                                      "frame_covariance.png")]
    if cfg.docs_path and not quick:
        outputs.append(cfg.docs_path)
    return ExperimentPlan(cfg, quick, jobs, [], out, outputs)


def _libero_plan(cfg: ExperimentConfig) -> ExperimentPlan:
    lib = cfg.libero
    runs, out = Path(cfg.runs_dir) / "libero_long", Path(cfg.output_dir) / "libero_long"
    episodes = lib.num_tasks * lib.trials_per_task
    train_jobs, eval_jobs = [], []
    for head in cfg.heads:
        for seed in cfg.seeds:
            run_dir = runs / f"{head}-seed{seed}"
            cmd = ["accelerate", "launch", "--config_file", lib.accelerate_config, "scripts/finetune.py",
                   "--config", lib.train_configs[head], "--head", head, "--seed", str(seed), "--run-dir", str(run_dir),
                   "--set", f"policy.backbone.checkpoint_path={lib.checkpoint_path}",
                   "--set", f"data.data_dir={lib.data_dir}"]
            job = TrainJob(head, seed, run_dir, cmd)
            train_jobs.append(job)
            eval_out = out / "episodes" / job.name
            eval_cmd = ["python", "scripts/eval_libero.py", "--policy", str(job.policy_dir),
                        "--suite", lib.suite, "--seeds", *map(str, lib.eval_seeds),
                        "--trials-per-task", str(lib.trials_per_task), "--workers", str(lib.eval_workers),
                        "--name", job.name, "--group", head, "--training-seed", str(seed),
                        "--out", str(eval_out)]
            eval_jobs.append(EvalJob(job.name, job.policy_dir, episodes * len(lib.eval_seeds), eval_out, eval_cmd))
    report = ["python", "scripts/report.py", *[str(j.out_dir / "episodes.jsonl") for j in eval_jobs],
              "--out", str(out / "report")]
    outputs = [f"{j.policy_dir}/ (policy directory)" for j in train_jobs]
    outputs += [f"{j.out_dir}/episodes.jsonl ({j.episodes} episodes)" for j in eval_jobs]
    outputs += [str(out / "report" / n) for n in ("summary.md", "summary.json", "summary.png")]
    return ExperimentPlan(cfg, False, train_jobs, eval_jobs, out, outputs, report)


def closed_loop_data_file(cfg: ExperimentConfig, task_id: int) -> Path:
    """The recorded demos of one task: ``<data_dir>/<task name>_demo.hdf5`` (the recorder's name)."""
    from libero_eval.suites import select_tasks  # LIBERO's task registry (no simulator is built)

    task = select_tasks(cfg.closed_loop.suite, [task_id])[0]
    return Path(cfg.closed_loop.data_dir) / f"{task.name}_demo.hdf5"


def _closed_loop_plan(cfg: ExperimentConfig) -> ExperimentPlan:
    """Per task x head x seed: train on that task's demos, evaluate on that task's official initial states."""
    cl = cfg.closed_loop
    runs, out = Path(cfg.runs_dir) / cfg.name, Path(cfg.output_dir) / cfg.name  # (a) and (b) side by side
    variant = variant_suffix(cfg)
    if not set(cl.only_seeds) <= set(cfg.seeds):
        raise ValueError(f"closed_loop.only_seeds: expected a subset of seeds {cfg.seeds}, got {cl.only_seeds}")
    train_jobs, eval_jobs, grid, grid_jobs = [], [], {}, []
    for task_id in cl.tasks:
        data_file = closed_loop_data_file(cfg, task_id)
        for head in cfg.heads:
            for seed in cfg.seeds:
                job = TrainJob(head, seed, runs / f"t{task_id}-{head}-seed{seed}", [], task=f"t{task_id}")
                grid[job.name] = out / f"episodes{variant}" / job.name / "episodes.jsonl"
                grid_jobs.append(job)
                if not in_block(cl, task_id, seed):
                    continue
                job.command = [sys.executable, "scripts/finetune.py", "--config", cl.train_config, "--head", head,
                               "--seed", str(seed), "--run-dir", str(job.run_dir),
                               "--set", f"data.data_dir={data_file}",
                               "--set", f"data.stats_dir={job.run_dir / 'data_statistics'}",
                               "--set", "run.progress_bar=false", *cl.train_overrides]
                train_jobs.append(job)
                eval_out = out / f"episodes{variant}" / job.name
                eval_cmd = [sys.executable, "scripts/eval_libero.py", "--policy", str(job.policy_dir),
                            "--suite", cl.suite, "--tasks", str(task_id), "--seeds", *map(str, cl.eval_seeds),
                            "--trials-per-task", str(cl.trials_per_task), "--workers", str(cl.eval_workers),
                            "--name", job.name, "--group", head, "--training-seed", str(seed), "--out", str(eval_out),
                            "--set", f"noise_seeding={cl.noise_seeding}"]
                if cl.eval_resolution is not None:
                    eval_cmd += ["--set", f"resolution={cl.eval_resolution}"]
                eval_jobs.append(EvalJob(job.name, job.policy_dir, cl.trials_per_task * len(cl.eval_seeds),
                                         eval_out, eval_cmd))
    planned = {j.name for j in eval_jobs}
    report = closed_loop_report_command(cfg, {n: p for n, p in grid.items() if n in planned or p.is_file()}, out)
    outputs = [f"{j.policy_dir}/ (policy directory)" for j in train_jobs]
    outputs += [f"{j.out_dir}/episodes.jsonl ({j.episodes} episodes)" for j in eval_jobs]
    outputs += [str(closed_loop_report_dir(cfg, out) / n) for n in ("summary.md", "summary.json", "summary.png")]
    if cfg.docs_path:
        outputs.append(cfg.docs_path)
    return ExperimentPlan(cfg, False, train_jobs, eval_jobs, out, outputs, report, grid, grid_jobs)


def in_block(cl, task_id: int, seed: int) -> bool:
    """Whether a grid cell belongs to this command's block (``only_tasks`` / ``only_seeds``; empty: all)."""
    return (not cl.only_tasks or task_id in cl.only_tasks) and (not cl.only_seeds or seed in cl.only_seeds)


def closed_loop_report_command(cfg: ExperimentConfig, episodes: dict[str, Path], out: Path) -> list[str]:
    """The harness's report over the given cells' episode files (every cell evaluated so far, any block)."""
    heads = cfg.heads
    compare = [arg for a, b in cfg.closed_loop.comparisons if a in heads and b in heads for arg in ("--compare", a, b)]
    return [sys.executable, "scripts/report.py", *map(str, episodes.values()), "--out",
            str(closed_loop_report_dir(cfg, out)), *compare]


def variant_suffix(cfg: ExperimentConfig) -> str:
    """'' for the harness's default sampler seeding, else ``-noise-<mode>``: a re-evaluation of the same trained
    policies keeps its episodes and report beside the default's (its records carry their own identity)."""
    mode = cfg.closed_loop.noise_seeding
    return "" if mode == "chunk" else f"-noise-{mode}"


def closed_loop_report_dir(cfg: ExperimentConfig, out: Path) -> Path:
    return out / f"report{variant_suffix(cfg)}"


def make_plan(cfg: ExperimentConfig, quick: bool = False) -> ExperimentPlan:
    if cfg.mode == "study":
        raise ValueError("make_plan: mode 'study' is planned by vla_lie_head.study.runner.make_jobs")
    if cfg.mode in ("libero_long", "libero_closed_loop"):
        if quick:
            raise ValueError(f"--quick exists only for the synthetic CPU study; mode {cfg.mode} is full size")
        return _libero_plan(cfg) if cfg.mode == "libero_long" else _closed_loop_plan(cfg)
    return _synthetic_plan(cfg, quick)


def check_inputs(cfg: ExperimentConfig) -> None:
    """Refuse clearly, before anything runs, when an input the plan names is missing."""
    problems = []
    if cfg.mode == "libero_long":
        lib = cfg.libero
        ckpt = Path(lib.checkpoint_path)
        if not ckpt.is_dir():
            problems.append(f"libero.checkpoint_path: OpenVLA checkpoint directory {ckpt} does not exist")
        elif not (ckpt / "config.json").is_file():
            problems.append(f"libero.checkpoint_path: {ckpt} has no config.json (not an OpenVLA checkpoint directory)")
        data = Path(lib.data_dir)
        if not data.is_dir():
            problems.append(f"libero.data_dir: LIBERO data directory {data} does not exist")
        elif not any(data.glob("*.hdf5")):
            problems.append(f"libero.data_dir: {data} holds no *.hdf5 demo files")
        for head in cfg.heads:
            path = lib.train_configs.get(head)
            if path is None or not Path(path).is_file():
                problems.append(f"libero.train_configs.{head}: training config {path} not found")
        if not Path(lib.accelerate_config).is_file():
            problems.append(f"libero.accelerate_config: {lib.accelerate_config} not found")
    elif cfg.mode == "libero_closed_loop":
        if not Path(cfg.closed_loop.train_config).is_file():
            problems.append(f"closed_loop.train_config: {cfg.closed_loop.train_config} not found")
        for task_id in cfg.closed_loop.only_tasks or cfg.closed_loop.tasks:
            path = closed_loop_data_file(cfg, task_id)
            if not path.is_file():
                problems.append(f"closed_loop.data_dir: task {task_id}'s demos {path} not found (record them: "
                                "scripts/record_scripted_demos.py, then scripts/regenerate_libero_dataset.py)")
    elif cfg.mode == "synthetic":
        if not Path(cfg.synthetic.train_config).is_file():
            problems.append(f"synthetic.train_config: {cfg.synthetic.train_config} not found")
    if problems:
        raise FileNotFoundError("the experiment cannot start:\n  " + "\n  ".join(problems))
