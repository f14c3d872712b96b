"""What a submission asks the cluster for: one dataclass, the same for evaluation, the study and training."""

from __future__ import annotations

from dataclasses import dataclass, field

CLUSTER_ENGINES = ("none", "slurm")


@dataclass
class ClusterConfig:
    """``engine: none`` runs on this machine (the default); ``slurm`` submits through ``submitit``."""

    engine: str = "none"
    partition: str | None = None  # None: the cluster's default partition
    time_min: int = 240  # each job's (array task's) time limit
    cpus_per_task: int | None = None  # None: what the job needs (an evaluation shard: its workers + 1)
    gpus_per_task: int = 0  # GPUs per array task (evaluation, study) or per node (training: --gpus-per-node)
    mem_gb: float | None = None  # None: the partition's default
    array_parallelism: int = 64  # array tasks running at once
    shards: int | None = None  # evaluation: shards per policy (None: one per 50 episodes); fixed once submitted
    serve_policy: bool = False  # evaluation: one policy-server job (GPU) for the CPU shards instead of a policy each
    serve_gpus: int = 1  # the server job's GPUs
    serve_partition: str | None = None  # the server job's partition (None: ``partition``)
    nodes: int = 1  # training: nodes, each starting `accelerate launch` with gpus_per_task processes
    tasks_per_node: int = 1  # training: launchers per node (1; 2 lets one node stand in for two, as the tests do)
    max_requeues: int = 3  # training: how often a preempted job requeues itself
    poll_s: float = 10.0  # how often the waiting command looks at the jobs
    wait: bool = True  # False: submit and return (rerun the same command to collect and resume)
    slurm_parameters: dict = field(default_factory=dict)  # more sbatch options, e.g. {account: x, qos: y}
    setup: list[str] = field(default_factory=list)  # shell lines run first in each job (module load ...)

    def __post_init__(self) -> None:
        if self.engine not in CLUSTER_ENGINES:
            raise ValueError(f"cluster.engine {self.engine!r}: expected one of {CLUSTER_ENGINES}")
        for name in ("time_min", "array_parallelism", "nodes", "tasks_per_node"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"cluster.{name} must be >= 1, got {getattr(self, name)}")
        if self.gpus_per_task < 0 or self.max_requeues < 0:
            raise ValueError("cluster.gpus_per_task and cluster.max_requeues must be >= 0")
        if self.cpus_per_task is not None and self.cpus_per_task < 1:
            raise ValueError(f"cluster.cpus_per_task must be >= 1 or null, got {self.cpus_per_task}")
        if self.shards is not None and self.shards < 1:
            raise ValueError(f"cluster.shards must be >= 1 or null, got {self.shards}")
        if self.serve_policy and not self.wait:
            raise ValueError("cluster.serve_policy: the command must wait (it stops the server when the shards end)")
        if self.poll_s <= 0:
            raise ValueError(f"cluster.poll_s must be > 0, got {self.poll_s}")

    @property
    def on_slurm(self) -> bool:
        return self.engine == "slurm"
