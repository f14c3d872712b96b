"""``vla-finetune``'s Slurm options: the flags, the :class:`ClusterConfig` they make, the job's own arguments."""

from __future__ import annotations

import argparse
from collections.abc import Sequence

from vla_lie_head.cluster.config import ClusterConfig

# flag -> (ClusterConfig field, type, help); each takes one value
VALUE_FLAGS: dict[str, tuple[str, type, str]] = {
    "--nodes": ("nodes", int, "nodes; each starts `accelerate launch` (default 1)"),
    "--gpus-per-node": ("gpus_per_task", int, "GPUs per node = training processes per node (0: one CPU process)"),
    "--tasks-per-node": ("tasks_per_node", int, "launchers per node (1; 2 makes one node stand in for two)"),
    "--partition": ("partition", str, "Slurm partition (default: the cluster's)"),
    "--time-min": ("time_min", int, "the job's time limit in minutes (default 240); it requeues when preempted"),
    "--cpus-per-task": ("cpus_per_task", int, "CPUs per node (default 4 per GPU, 1 without)"),
    "--mem-gb": ("mem_gb", float, "memory per node in GB (default: the partition's)"),
    "--max-requeues": ("max_requeues", int, "how often a preempted job requeues itself (default 3)"),
    "--poll-s": ("poll_s", float, "how often the waiting command looks at the job (default 10)"),
}
FLAGS = {"--cluster": "engine", "--no-wait": "wait"}


def add_cluster_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("on a Slurm cluster (--cluster slurm; vla_lie_head/cluster/training.py)")
    g.add_argument("--cluster", choices=["none", "slurm"], default="none",
                   help="slurm: submit the run as one Slurm job (submitit) and follow it")
    for flag, (_, tp, text) in VALUE_FLAGS.items():
        g.add_argument(flag, dest=f"cluster_{flag[2:].replace('-', '_')}", type=tp, default=None, help=text)
    g.add_argument("--no-wait", action="store_true", help="submit and return (the job runs on)")


def cluster_config(args: argparse.Namespace) -> ClusterConfig:
    values = {field: getattr(args, f"cluster_{flag[2:].replace('-', '_')}") for flag, (field, _, _) in VALUE_FLAGS.items()}
    return ClusterConfig(engine=args.cluster, wait=not args.no_wait, **{k: v for k, v in values.items() if v is not None})


def job_arguments(argv: Sequence[str], parser: argparse.ArgumentParser) -> list[str]:
    """``argv`` less the cluster options and ``--launch CONFIG`` (or argparse's abbreviations of them, resolved
    against ``parser``'s options as argparse did): what every task's trainer is given."""
    with_value = set(VALUE_FLAGS) | {"--cluster", "--launch"}
    options = [o for a in parser._actions for o in a.option_strings if o.startswith("--")]
    out: list[str] = []
    i = 0
    while i < len(argv):
        token = argv[i]
        if token == "--":
            return out + list(argv[i:])
        name, eq, _ = token.partition("=")
        matches = [o for o in options if o.startswith(name)] if name.startswith("--") else []
        name = name if name in options else (matches[0] if len(matches) == 1 else name)
        if name in with_value:
            i += 1 if eq else 2
            continue
        if name == "--no-wait":
            i += 1
            continue
        out.append(token)
        i += 1
    return out
