"""``vla-eval`` / ``scripts/eval_libero.py``: evaluate policies on LIBERO with OpenVLA-OFT's protocol.

Parallel, sharded and resumable. Every field of the job (``libero_eval.config.EvalJobConfig``) can be
set with ``--set key=value`` (the value parsed as YAML, checked against the field's type), on top of
``--config``; the flags below are shorthands that go through the same grammar (``--seeds 0 1`` is
``--set seeds=[0,1]``; ``--set`` wins over them).

  vla-eval --policy random --suite libero_10 --seeds 0 1 --trials-per-task 1 --max-steps 20 \\
      --workers 2 --out runs/eval_smoke
  vla-eval --config configs/eval_libero_long.yaml --shard 0/4 --set worker_timeout_s=1800
  vla-eval --config configs/eval_libero_long.yaml --cluster slurm --partition gpu --gpus-per-task 1 \\
      --time-min 240                         # a Slurm job array of shards; rerun it to run what is missing

LeRobot's names work too, as aliases of the same overrides: --policy.path, --policy.device, --env.task,
--env.task_ids, --eval.n_episodes (episodes per task and eval seed here), --eval.batch_size (simulator
workers), --output_dir, --seed.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys

from vla_lie_head.cli.common import add_set_option, error_text


# shorthand flag -> (field of EvalJobConfig, nargs, help); their text is an override of that field
SHORTHANDS: dict[str, tuple[str, str | None, str]] = {
    "--suite": ("suite", "+", "suite(s): libero_10 ..., or LIBERO-PRO <base>_{swap,object,lan,task}"),
    "--seeds": ("seeds", "+", "eval seeds"),
    "--trials-per-task": ("trials_per_task", None, "episodes per task and seed"),
    "--tasks": ("tasks", "+", "task ids or names (none: every task)"),
    "--workers": ("workers", None, "simulator worker processes"),
    "--shard": ("shard", None, "i/n: run the i-th of n contiguous parts of the episode list, or 'auto'"),
    "--max-steps": ("max_steps", None, "override the suite's step limit (smoke runs)"),
    "--out": ("out", None, "output directory (episodes.jsonl, summary.{json,md,png}, videos/)"),
    "--device": ("device", None, "torch device of the policy"),
    "--video-episodes": ("video_episodes", "+", "N (trials 0..N-1 of each task) or task:trial items"),
    "--gripper-convention": ("gripper_convention", None, "libero (-1 open, +1 close) or oft ([0, 1], 1 = open)"),
    "--proprio-rotation": ("proprio_rotation", None, "robosuite or shortest"),
    "--batch-wait-s": ("batch_wait_s", None, "hold a policy batch this long for busy workers (slow policies)"),
    "--crashes": ("crashes", None, "an episode that crashed: failure (default, OpenVLA-OFT's rule) or exclude (left "
                                   "out of the rates); counted beside every rate either way"),
    "--policy-batching": ("policy_batching", None,
                          "per_sample (default): one policy call per waiting episode, episodes bit-identical with "
                          "any number of workers; batched: one call for all waiting workers (faster on a GPU, "
                          "not reproducible)"),
    # on a Slurm cluster (libero_eval/cluster.py): the shards as one job array through submitit
    "--cluster": ("cluster.engine", None, "slurm: run the job as a Slurm job array of shards (none: here)"),
    "--shards": ("cluster.shards", None, "with --cluster: shards per policy (default: one per 50 episodes)"),
    "--partition": ("cluster.partition", None, "with --cluster: the Slurm partition"),
    "--time-min": ("cluster.time_min", None, "with --cluster: each shard's time limit in minutes"),
    "--cpus-per-task": ("cluster.cpus_per_task", None, "with --cluster: CPUs per shard (default: workers + 1)"),
    "--gpus-per-task": ("cluster.gpus_per_task", None, "with --cluster: GPUs per shard (a policy loaded in it)"),
    "--array-parallelism": ("cluster.array_parallelism", None, "with --cluster: shards running at once"),
    "--serve-gpus": ("cluster.serve_gpus", None, "with --serve-policy: the server job's GPUs (default 1)"),
    "--serve-partition": ("cluster.serve_partition", None, "with --serve-policy: the server job's partition"),
}


# LeRobot's lerobot-eval names -> the shorthand flag they stand for (same field, same grammar)
LEROBOT_ALIASES: dict[str, str] = {
    "--policy.path": "--policy", "--policy.device": "--device", "--env.task": "--suite", "--env.task_ids": "--tasks",
    "--eval.n_episodes": "--trials-per-task", "--eval.batch_size": "--workers", "--output_dir": "--out",
    "--seed": "--seeds",
}


def _defaults() -> dict[str, object]:
    """The job's field defaults, for --help (libero_eval.config imports no torch)."""
    import dataclasses

    from ..config import EvalJobConfig

    out: dict[str, object] = {}
    for f in dataclasses.fields(EvalJobConfig):
        if f.default is not dataclasses.MISSING:
            out[f.name] = f.default
        elif f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
            out[f.name] = f.default_factory()  # type: ignore[misc]
    return out


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="vla-eval", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    defaults = _defaults()
    p.add_argument("--config", help="YAML job file (keys of libero_eval.config.EvalJobConfig)")
    p.add_argument("--policy", "--policy.path", action="append",
                   help="policy directory, oft:<OFT checkpoint dir>[@unnorm_key] (with --gripper-convention oft), "
                        "baseline (random, zero), scripted (privileged-state expert) or policy server "
                        "ws://host:port; repeatable")
    p.add_argument("--name", help="policy id for the records (single --policy only)")
    p.add_argument("--group", help="group label for the report (single --policy only; default: head name)")
    p.add_argument("--training-seed", type=int, help="training seed label (single --policy only)")
    aliases: dict[str, list[str]] = {}
    for alias, flag in LEROBOT_ALIASES.items():
        aliases.setdefault(flag, []).append(alias)
    for flag, (field, nargs, text) in SHORTHANDS.items():
        default = defaults.get(field)
        shown = " ".join(map(str, default)) if isinstance(default, list) else default
        shown = "none" if default in (None, []) else shown
        names = [flag] + [a for a in aliases.get(flag, []) if a != "--policy.path"]
        p.add_argument(*names, dest=field, nargs=nargs, help=f"{text} (= --set {field}=...; default: {shown})")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (= --set progress=false)")
    p.add_argument("--serve-policy", action="store_true",
                   help="with --cluster: one policy-server job (vla-serve, GPU) for the CPU shards, not a policy per "
                        "shard (= --set cluster.serve_policy=true)")
    p.add_argument("--no-wait", action="store_true",
                   help="with --cluster: submit and return; the same command again collects (= --set cluster.wait=false)")
    add_set_option(p, "--set worker_timeout_s=1800 --set render_every_step=true")
    p.add_argument("--print-config", action="store_true", help="print the resolved job and exit")
    p.add_argument("--json", action="store_true", help="print the full result (paths, run statistics) as JSON")
    p.add_argument("-v", "--verbose", action="store_true")
    return p


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    return build_parser().parse_args(argv)


def job_overrides(a: argparse.Namespace) -> list[str]:
    """The flags as ``field=value`` overrides, in the grammar of ``--set`` (which comes last and wins)."""
    from vla_lie_head.utils.config import flag_override

    out: list[str] = []
    for field, nargs, _ in SHORTHANDS.values():
        raw = getattr(a, field)
        if field == "suite" and raw is not None and len(raw) == 1:
            raw = raw[0]  # one suite is the scalar form of the field
        out += flag_override(field, raw)
    if a.no_progress:
        out.append("progress=false")
    if a.no_wait:
        out.append("cluster.wait=false")
    if a.serve_policy:
        out.append("cluster.serve_policy=true")
    if a.policy:
        if len(a.policy) > 1 and (a.name or a.group or a.training_seed is not None):
            raise ValueError("--name/--group/--training-seed apply to a single --policy; use --config for several")
        labels = {"name": a.name, "group": a.group, "training_seed": a.training_seed}
        entries = [{"path": p, **{k: v for k, v in labels.items() if v is not None}} for p in a.policy]
        out.append(f"policies={json.dumps(entries)}")  # JSON is YAML
    return out + list(a.overrides)


def build_config(a: argparse.Namespace):
    from ..config import load_job_config

    return load_job_config(a.config, job_overrides(a))


def main(argv: list[str] | None = None) -> int:
    a = parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if a.verbose else logging.INFO,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    from ..evaluate import evaluate

    cfg = None
    try:
        cfg = build_config(a)
        if a.print_config:
            from vla_lie_head.utils.config import to_dict

            print(json.dumps(to_dict(cfg), indent=2))
            return 0
        result = evaluate(cfg)
    except (ValueError, KeyError, FileNotFoundError, FileExistsError, TypeError) as err:
        print(f"error: {error_text(err)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        where = f"kept in {interrupted_where(cfg)}" if cfg is not None else "untouched"
        print(f"\ninterrupted: the finished episodes are {where}; the same command resumes", file=sys.stderr)
        return 130
    if a.json:
        print(json.dumps(result, indent=2, default=str))
    else:
        for line in result_lines(result):
            print(line)
    failed = all_crashed_lines(result)
    for line in failed:
        print(f"error: {line}", file=sys.stderr)
    return 1 if failed else 0


def interrupted_where(cfg) -> str:
    """The episode file an interrupted job was writing."""
    from pathlib import Path

    from ..evaluate import episodes_path, parse_shard

    return str(episodes_path(Path(cfg.out), parse_shard(cfg.shard)))


def all_crashed_lines(result: dict) -> list[str]:
    """One line per policy whose every episode in this run crashed: its results say nothing, so the command
    fails (exit 1) rather than report 0 successes as if the policy had been evaluated."""
    lines = []
    for run in result["runs"]:
        if run.get("ran") and run["crashes"] == run["episodes"]:
            first = (run.get("first_error") or "").strip().splitlines()
            why = f" (first: {first[-1][:200]})" if first else ""
            lines.append(f"policy {run['policy_id']}: all {run['episodes']} episodes crashed{why}; "
                         f"records in {result['episodes_file']}")
    return lines


def result_lines(result: dict) -> list[str]:
    """One line per policy, then where the summary and the records are (``--json``: everything)."""
    if "shards" in result:  # a job array (libero_eval/cluster.py): what is recorded, per policy
        return cluster_lines(result)
    lines = []
    for run in result["runs"]:
        if not run.get("ran"):
            lines.append(f"{run['policy_id']}: nothing to run ({run['skipped']} episodes already recorded)")
            continue
        as_failures = result.get("crashes", "failure") == "failure"
        done = run["episodes"] if as_failures else run["episodes"] - run["crashes"]
        rate = f"{100.0 * run['successes'] / done:.1f}%" if done else "n/a"
        rule = "counted as failures" if as_failures else "left out"
        lines.append(f"{run['policy_id']}: {run['successes']}/{done} successes ({rate}), "
                     f"{run['crashes']} crashes ({rule}), "
                     f"{run['ran']} episodes run, {run['skipped']} already recorded, {run['wall_s'] / 60:.1f} min")
    summary = (result.get("summary") or {}).get("markdown")
    lines.append(f"summary: {summary}" if summary else f"episodes: {result['episodes_file']}")
    if summary:
        lines.append(f"episodes: {result['episodes_file']}")
    return lines


def cluster_lines(result: dict) -> list[str]:
    """A job array's outcome: per policy the episodes recorded, then the shards still missing episodes."""
    lines = []
    for run in result["runs"]:
        done = run["episodes"] - run["crashes"]
        rate = f"{100.0 * run['successes'] / done:.1f}%" if done else "n/a"
        lines.append(f"{run['policy_id']}: {run['successes']}/{done} successes ({rate}), {run['crashes']} crashes, "
                     f"{run['episodes']} episodes recorded")
    if result["missing_shards"]:
        lines.append(f"{len(result['missing_shards'])} of {result['shards']} shards miss episodes: rerun the command")
    summary = (result.get("summary") or {}).get("markdown")
    if summary:
        lines.append(f"summary: {summary}")
    lines.append(f"episodes: {result['episodes_file']}")
    return lines
