"""Running the project's jobs on a Slurm cluster through ``submitit`` (evaluation shards, study runs, training).

``config`` holds the one dataclass every command's ``--cluster`` options fill; ``slurm`` builds the
executors and reads the jobs' states; ``training`` is the submission behind ``vla-finetune --cluster slurm``.
"""

from .config import CLUSTER_ENGINES, ClusterConfig

__all__ = ["CLUSTER_ENGINES", "ClusterConfig"]
