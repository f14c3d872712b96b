"""``vla-finetune`` / ``scripts/finetune.py``: fine-tune a VLA policy with one of the registered action heads.

Examples:
  accelerate launch --config_file configs/accelerate/local.yaml scripts/finetune.py --head lie   # the CPU demo
  python scripts/finetune.py --head l1 --set optim.max_steps=50     # the same without the launcher
  vla-finetune --head l1 --set optim.max_steps=50                   # the installed command
  accelerate launch scripts/finetune.py --head lie --resume         # continue from the latest checkpoint
  python scripts/finetune.py --export runs/lie-seed7/checkpoints/step_00000500   # a checkpoint -> a policy dir
  vla-finetune --launch configs/accelerate/cpu_2proc.yaml --head lie \\
      --set run.run_name=lie-seed7-2proc                            # two CPU processes (gloo), no GPU needed
  accelerate launch --config_file configs/accelerate/cpu_2proc.yaml scripts/finetune.py --head lie \\
      --set run.run_name=lie-seed7-2proc                            # the same under plain accelerate launch
  accelerate launch --config_file configs/accelerate/ddp.yaml scripts/finetune.py \\
      --config configs/libero_long_lie.yaml                         # OFT's LIBERO-Long recipe on 8 GPUs
  vla-finetune --cluster slurm --nodes 2 --gpus-per-node 8 --partition gpu --time-min 1440 \\
      --config configs/libero_long_lie.yaml                         # the same on 2 Slurm nodes; requeues on preemption

LeRobot's names work too, as aliases: --steps N (optim.max_steps), --output_dir DIR (the run directory),
--batch_size N (optim.batch_size), --save_freq N (run.save_every), --optimizer.lr X (optim.lr), --seed N.

Overrides: any config field as key.sub=value (value parsed as YAML, checked against the field's type),
with --set or positionally, e.g. `optim.lr=1e-4 run.save_every=500 data.data_dir=/data/libero_10`.
Sections: policy (backbone, head), data, loader, optim, run, seed, heads.<name> (per-head tweaks applied
when that head is chosen). --seed and --run-dir are shorthands for seed=N and run.output_dir/run.run_name.
--launch CONFIG checks the config and the run directory in this process, then starts
`accelerate launch --config_file CONFIG` on the same arguments: a refusal is its one line, with any number
of processes (vla_lie_head/cli/front_end.py).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from vla_lie_head.utils.config import flag_override

from .cluster_flags import add_cluster_options, cluster_config, job_arguments
from .common import add_set_option, error_text, is_first_process
from .front_end import launch
from .launch import end_launch_quietly

DEFAULT_HEAD = "lie"  # the bare run's head (configs/default.yaml names no head)
# the registry's names (vla_lie_head.heads.registry.HEADS; a test keeps them equal): importing the registry
# brings torch, and --help should not wait for it
HEAD_NAMES = ("euclidean", "l1", "lie", "rot6d", "rotmat9", "so3xr3")
# LeRobot's lerobot-train flags -> the config field they set (same override grammar as --set)
LEROBOT_ALIASES = {"--steps": "optim.max_steps", "--batch_size": "optim.batch_size", "--save_freq": "run.save_every",
                   "--optimizer.lr": "optim.lr"}


def expected_errors() -> tuple[type[BaseException], ...]:
    """Configuration and input problems (one line, exit 2); imported late, as the training code brings torch."""
    from vla_lie_head.training.checkpoint import CheckpointError

    return (FileExistsError, FileNotFoundError, KeyError, ValueError, CheckpointError)


def stopped_by_signal() -> type[BaseException]:
    """The trainer's stop on SIGTERM / SIGUSR1 (imported late, as the training code brings torch)."""
    from vla_lie_head.training.stop_signals import TrainingStopped

    return TrainingStopped


def build_parser() -> argparse.ArgumentParser:
    doc = __doc__ or ""
    p = argparse.ArgumentParser(prog="vla-finetune", description=doc.split("\n")[0], epilog=doc.split("\n", 2)[2],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--head", choices=HEAD_NAMES, default=None,
                   help=f"action head (default: the config file's policy.head.name; {DEFAULT_HEAD} with "
                        "configs/default.yaml)")
    p.add_argument("--config", default=None, help="YAML config (default: configs/default.yaml)")
    p.add_argument("--seed", default=None, help="training seed: shorthand for --set seed=N (default: the config's)")
    p.add_argument("--run-dir", "--output_dir", dest="run_dir", default=None,
                   help="run directory (default: <run.output_dir>/<run.run_name or head-seedN>)")
    for flag, field in LEROBOT_ALIASES.items():
        p.add_argument(flag, dest=f"alias:{field}", default=None, metavar="VALUE",
                       help=f"LeRobot's name for --set {field}=VALUE")
    p.add_argument("--resume", nargs="?", const="latest", default=None, metavar="PATH",
                   help="continue a run: alone, from the latest checkpoint of the run directory; with PATH, "
                        "from that checkpoint directory (or that run directory's latest)")
    add_set_option(p, "--set optim.lr=1e-4; positional KEY=VALUE works too")
    p.add_argument("--print-config", action="store_true", help="print the resolved config and exit")
    p.add_argument("--export", metavar="CHECKPOINT",
                   help="write a policy directory from a checkpoint (or a run directory's latest) and exit; "
                        "evaluate it with eval_libero.py --policy")
    p.add_argument("--out", help="with --export: the policy directory (default: <run_dir>/policy-step_XXXXXXXX)")
    p.add_argument("--launch", metavar="CONFIG",
                   help="check the config and the run directory here, then run the training under `accelerate "
                        "launch --config_file CONFIG` (e.g. configs/accelerate/cpu_2proc.yaml); a refusal is one "
                        "line and no launcher starts")
    p.add_argument("overrides_pos", nargs="*", metavar="KEY=VALUE", help="config overrides")
    add_cluster_options(p)
    return p


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    return build_parser().parse_args(argv)


def overrides_of(args: argparse.Namespace) -> list[str]:
    """The shorthand flags as the overrides they stand for, then ``--set`` and positional ones (later wins)."""
    out = flag_override("seed", args.seed)
    for field in LEROBOT_ALIASES.values():
        out += flag_override(field, getattr(args, f"alias:{field}", None))
    if args.run_dir is not None:
        run_dir = Path(args.run_dir)
        out += flag_override("run.output_dir", str(run_dir.parent)) + flag_override("run.run_name", run_dir.name)
    return out + list(args.overrides) + list(args.overrides_pos)


def _config(args: argparse.Namespace):
    from vla_lie_head.training import build_train_config

    head = args.head if args.head is not None or args.config is not None else DEFAULT_HEAD
    return build_train_config(args.config, head=head, overrides=overrides_of(args))


def _submit(args: argparse.Namespace, argv: list[str]) -> int:
    """``--cluster slurm``: the checks ``--launch`` runs, then one Slurm job; follow it unless ``--no-wait``."""
    if args.export or args.print_config:
        raise ValueError("--cluster slurm submits a training run; --export and --print-config run without it")
    from vla_lie_head.cluster.training import submit_training, wait_for_training
    from vla_lie_head.training.run_files import check_before_launch

    from .front_end import check_accelerate_config

    cc = cluster_config(args)
    cfg = _config(args)
    if args.launch is not None:
        check_accelerate_config(args.launch)
    check_before_launch(cfg, args.resume)
    run_dir = cfg.run_dir.resolve()
    job = submit_training(cc, job_arguments(argv, build_parser()), run_dir, args.launch)
    return wait_for_training(job, run_dir, cc.poll_s) if cc.wait else 0


def _run(args: argparse.Namespace, argv: list[str]) -> int:
    if args.cluster == "slurm":
        return _submit(args, argv)
    if args.launch is not None:
        if args.export or args.print_config:
            raise ValueError("--launch starts a training run; --export and --print-config run without it")
        from vla_lie_head.training.run_files import check_before_launch

        return launch(args.launch, argv, check=lambda: check_before_launch(_config(args), args.resume))
    if args.export:
        from vla_lie_head.training.export import export_checkpoint

        print(f"policy directory: {export_checkpoint(args.export, args.out)}")
        return 0
    from vla_lie_head.training import config_to_yaml, summarize, train

    cfg = _config(args)
    if args.print_config:
        print(config_to_yaml(cfg))
        return 0
    result = train(cfg, resume=args.resume)
    if is_first_process():
        print(summarize(result))
        print(f"policy directory: {result.policy_dir}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Configuration and input problems: one line and exit 2 (the run directory untouched); a diverged
    loss: one line and exit 1; SIGTERM / SIGUSR1: a checkpoint of the last step, then exit 128 + signal.
    In a multi-process launch every rank meets the same refusal; rank 0 says it, and a launch ends without
    the launcher's traceback (``launch.end_launch_quietly``). With ``--launch`` the refusals are met here,
    before any launcher (``front_end``)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parse_args(argv)
    try:
        return _run(args, argv)
    except expected_errors() as err:
        if is_first_process():
            print(f"finetune: error: {error_text(err)}", file=sys.stderr)
        end_launch_quietly(2)
        return 2
    except stopped_by_signal() as stop:  # SIGTERM / SIGUSR1: the checkpoint is written (the trainer said so)
        end_launch_quietly(stop.exit_code)
        return stop.exit_code
    except FloatingPointError as err:  # the training diverged
        print(f"finetune: error: {error_text(err)}", file=sys.stderr)
        end_launch_quietly(1)
        return 1


if __name__ == "__main__":  # `python -m vla_lie_head.cli.finetune`: what `--launch` starts under the launcher
    raise SystemExit(main())
