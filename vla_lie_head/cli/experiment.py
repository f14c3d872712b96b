"""``vla-experiment`` / ``scripts/run_experiment.py``: train every head over several seeds, measure, write results/.

Examples:
  python scripts/run_experiment.py                 # the geometry study: tasks delta/keypose/chunk x 6 heads x
                                                   # 5 training seeds, scored against the true distribution
  python scripts/run_experiment.py --quick         # the same at toy size, ~1 min on 2 cores (what CI runs)
  python scripts/run_experiment.py --cluster slurm --partition cpu   # every run one Slurm array task
  python scripts/run_experiment.py --config configs/experiment_vla.yaml
                                                   # the tiny VLA backbone on the synthetic demo dataset
  python scripts/run_experiment.py --config configs/experiment_libero_long.yaml --dry-run
                                                   # the LIBERO-Long plan: 9 trainings, 9 x 500 episodes
Reruns continue where a previous run stopped (finished trainings and measurements are kept).
"""

from __future__ import annotations

import argparse
import logging

from .common import add_set_option, one_line_errors


def build_parser() -> argparse.ArgumentParser:
    doc = __doc__ or ""
    p = argparse.ArgumentParser(prog="vla-experiment", description=doc.split("\n")[0],
                                epilog=doc.split("\n", 2)[2], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", default="configs/experiment_cpu.yaml",
                   help="experiment YAML (default: configs/experiment_cpu.yaml)")
    p.add_argument("--quick", action="store_true", help="short trainings, 2 seeds: a check of about a minute")
    p.add_argument("--dry-run", action="store_true", help="print the jobs and outputs, check inputs, run nothing")
    p.add_argument("--cluster", choices=["none", "slurm"], default=None,
                   help="slurm: every study run (task x head x seed) one Slurm array task (= --set cluster.engine=slurm)")
    p.add_argument("--partition", help="with --cluster slurm: the partition (= --set cluster.partition=...)")
    p.add_argument("--time-min", help="with --cluster slurm: each run's time limit in minutes")
    add_set_option(p, "--set study.seeds=[0,1] or --set libero.checkpoint_path=/models/openvla-7b")
    return p


def cluster_overrides(args: argparse.Namespace) -> list[str]:
    """The cluster flags as overrides (``--set`` comes after them and wins)."""
    from vla_lie_head.utils.config import flag_override

    return (flag_override("cluster.engine", args.cluster) + flag_override("cluster.partition", args.partition)
            + flag_override("cluster.time_min", args.time_min))


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")

    def body() -> int:
        from vla_lie_head.experiment import load_experiment_config
        from vla_lie_head.experiment.runner import run_experiment

        cfg = load_experiment_config(args.config, cluster_overrides(args) + list(args.overrides))
        run_experiment(cfg, quick=args.quick, dry_run=args.dry_run, progress=lambda m: print(m, flush=True))
        return 0

    return one_line_errors("", body, (FileNotFoundError, ValueError, KeyError))
