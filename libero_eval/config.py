"""Evaluation job configs: one or several policies x eval seeds, from the command line or a YAML file."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from vla_lie_head.contract import GRIPPER_CONVENTIONS, NOISE_SEEDINGS, PROPRIO_ROTATIONS
from vla_lie_head.cluster.config import ClusterConfig
from vla_lie_head.utils.config import apply_overrides, from_dict, load_yaml

from .results import CRASH_MODES
from .suites import check_suite


@dataclass
class PolicyEntry:
    """One policy to evaluate: a directory or a baseline name, and the labels its records carry."""

    path: str
    name: str | None = None  # policy id in the records (default: directory name / baseline name)
    group: str | None = None  # what is averaged over seeds in the report (default: the head's name)
    training_seed: int | None = None  # default: read from the policy's config.json if present


@dataclass
class EvalJobConfig:
    policies: list[PolicyEntry | str] = field(default_factory=list)  # a str is a path (or a baseline)
    suite: str | list[str] = "libero_10"  # one suite or several (e.g. [libero_10, libero_10_swap])
    seeds: list[int] = field(default_factory=lambda: [0])
    trials_per_task: int = 50
    tasks: list[Any] | None = None  # ids or names; None = all
    workers: int = 2
    worker_threads: int | None = None  # threads per worker for llvmpipe/OpenMP/BLAS (None: usable cores // workers)
    shard: str | None = None  # "i/n" or "auto" (RANK / WORLD_SIZE)
    max_steps: int | None = None  # override of the suite's limit (smoke runs)
    out: str = "runs/eval"
    device: str = "cpu"
    video_episodes: list[str] = field(default_factory=list)  # "N" = trials 0..N-1 of every task, or "task:trial"
    gripper_convention: str = "libero"
    proprio_rotation: str = "robosuite"
    resolution: int = 256
    worker_timeout_s: float = 900.0
    batch_wait_s: float = 0.0  # wait up to this long to batch more workers into one policy call
    policy_batching: str = "per_sample"  # "per_sample" (episodes bit-identical however run) or "batched"
    noise_seeding: str = "chunk"  # the sampler seed per chunk or one per episode (protocol.NOISE_SEEDINGS)
    render_every_step: bool = False  # render cameras at every step (only needed for debugging)
    retry_crashed: bool = True  # rerun episodes recorded as crashes
    crashes: str = "failure"  # in rates: a crash is a failure (OpenVLA-OFT's rule) or "exclude"d; counted either way
    progress: bool = True
    summary: bool = True
    episodes_file: str | None = None  # the records' file name in ``out`` (None: by shard; a cluster shard names its own)
    known_records: list[str] = field(default_factory=list)  # more episode files whose finished episodes count as done
    cluster: ClusterConfig = field(default_factory=ClusterConfig)  # engine slurm: shards as a job array (cluster.py)

    def __post_init__(self) -> None:
        if not self.suites:
            raise ValueError("suite: give at least one suite")
        for s in self.suites:
            check_suite(s)
        if self.trials_per_task < 1:
            raise ValueError(f"trials_per_task: expected >= 1, got {self.trials_per_task}")
        if self.max_steps is not None and self.max_steps < 1:
            raise ValueError(f"max_steps: expected >= 1, got {self.max_steps}")
        if not self.seeds:
            raise ValueError("seeds: give at least one eval seed")
        if self.gripper_convention not in GRIPPER_CONVENTIONS:
            raise ValueError(f"gripper_convention {self.gripper_convention!r}: expected one of {GRIPPER_CONVENTIONS}")
        if self.proprio_rotation not in PROPRIO_ROTATIONS:
            raise ValueError(f"proprio_rotation {self.proprio_rotation!r}: expected one of {PROPRIO_ROTATIONS}")
        if self.noise_seeding not in NOISE_SEEDINGS:
            raise ValueError(f"noise_seeding {self.noise_seeding!r}: expected one of {NOISE_SEEDINGS}")
        if self.crashes not in CRASH_MODES:
            raise ValueError(f"crashes {self.crashes!r}: expected one of {CRASH_MODES}")
        self.policies = [p if isinstance(p, PolicyEntry) else _entry(p, i) for i, p in enumerate(self.policies)]
        oft = [p.path for p in self.policies if p.path.startswith("oft:")]
        if oft and self.gripper_convention != "oft":  # OFT checkpoints output the gripper in [0, 1], 1 = open
            raise ValueError(f"policies {oft}: OFT checkpoints need gripper_convention 'oft' "
                             f"(--gripper-convention oft), got {self.gripper_convention!r}")
        self.seeds = [int(s) for s in self.seeds]
        self.video_episodes = [str(v) for v in self.video_episodes]
        if self.cluster.on_slurm and self.shard not in (None, ""):
            raise ValueError(f"shard {self.shard!r}: --cluster slurm makes the shards itself; drop --shard")

    @property
    def suites(self) -> list[str]:
        """The suites of the job, in order, without repeats."""
        items = [self.suite] if isinstance(self.suite, str) else list(self.suite)
        return list(dict.fromkeys(str(s) for s in items))


def _entry(p: Any, i: int) -> PolicyEntry:
    if isinstance(p, str):
        return PolicyEntry(path=p)
    if isinstance(p, dict):
        return from_dict(PolicyEntry, p, f"policies[{i}]")
    raise TypeError(f"policies[{i}]: expected a path or a mapping with 'path', got {type(p).__name__}")


def load_job_config(path: str | None, overrides: list[str] | dict[str, Any] | None = None) -> EvalJobConfig:
    """A YAML job file (keys as ``EvalJobConfig``; none: the defaults) with overrides on top.

    ``overrides``: ``key=value`` strings in the grammar of ``--set`` (``vla_lie_head.utils.config``),
    or a mapping of field values (``None`` values are skipped).
    """
    data = load_yaml(path) if path else {}
    if isinstance(overrides, dict):
        data.update({k: v for k, v in overrides.items() if v is not None})
    else:
        apply_overrides(data, list(overrides or []), EvalJobConfig)
    where = str(path) if path else "the evaluation job"
    if path and overrides:
        where += " with the overrides"
    return from_dict(EvalJobConfig, data, where)
