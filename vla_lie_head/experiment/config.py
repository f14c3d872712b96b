"""Experiment configuration (dataclasses; YAML files in ``configs/experiment_*.yaml``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from vla_lie_head.cluster.config import ClusterConfig
from vla_lie_head.heads.registry import HEADS as REGISTERED_HEADS
from vla_lie_head.utils.config import apply_overrides, from_dict, load_yaml

MODES = ("study", "synthetic", "libero_long", "libero_closed_loop")
HEADS = tuple(REGISTERED_HEADS)  # the VLA runs (synthetic / LIBERO-Long) may use any registered head
DEFAULT_HEADS = ("l1", "euclidean", "lie")  # the experiment's default selection (the paper's comparison)


@dataclass
class SyntheticStudyConfig:
    """The CPU study on the synthetic SE(3) demo dataset with the tiny backbone."""

    train_config: str = "configs/default.yaml"
    train_overrides: list[str] = field(default_factory=lambda: ["optim.max_steps=1000",
                                                                "optim.num_steps_before_decay=750",
                                                                "run.eval_every=500", "run.save_every=500"])
    quick_overrides: list[str] = field(default_factory=lambda: ["optim.max_steps=40", "run.eval_every=40",
                                                                "run.save_every=40", "loader.max_val_samples=32"])
    quick_seeds: list[int] = field(default_factory=lambda: [0, 1])
    test_dir: str = "data/demo_test"      # held out: generated with another seed, never trained on
    test_seed: int = 1000
    test_num_demos: int = 16              # per task
    max_test_samples: int = 256
    quick_max_test_samples: int = 64
    num_mode_samples: int = 16            # sampled chunks per bimodal scene
    num_inference_steps: int = 10
    k_sweep: list[int] = field(default_factory=lambda: [1, 2, 5, 10, 20])
    quick_k_sweep: list[int] = field(default_factory=lambda: [1, 10])
    latency_repeats: int = 20
    frame_sigmas: list[float] = field(default_factory=lambda: [0.05, 0.1, 0.2, 0.4, 0.8])


@dataclass
class LiberoStudyConfig:
    """The full LIBERO-Long study (OpenVLA-7B, real data, GPUs): planned here, run on a cluster."""

    checkpoint_path: str = "/path/to/openvla-7b"
    data_dir: str = "/path/to/libero_10_no_noops"
    # one training config per head; a head without its file is refused by ``check_inputs`` when chosen
    train_configs: dict = field(default_factory=lambda: {h: f"configs/libero_long_{h}.yaml" for h in HEADS})
    accelerate_config: str = "configs/accelerate/ddp.yaml"
    suite: str = "libero_10"
    trials_per_task: int = 50
    num_tasks: int = 10
    eval_seeds: list[int] = field(default_factory=lambda: [0])
    eval_workers: int = 8


@dataclass
class ClosedLoopConfig:
    """Issue 23's closed loop on this CPU: scripted demos -> one small policy per task x head x seed (the
    privileged-state condition, ``configs/libero_state.yaml``) -> OFT's protocol in the real simulator."""

    suite: str = "libero_10"
    tasks: list[int] = field(default_factory=lambda: [0, 1, 7])
    data_dir: str = "data/libero_scripted/regenerated"  # <task name>_demo.hdf5 per task (record_scripted_demos.py)
    train_config: str = "configs/libero_state.yaml"
    train_overrides: list[str] = field(default_factory=list)
    trials_per_task: int = 50
    eval_seeds: list[int] = field(default_factory=lambda: [0])
    eval_workers: int = 2
    comparisons: list[list[str]] = field(default_factory=lambda: [["lie", "euclidean"], ["lie", "l1"],
                                                                  ["euclidean", "l1"]])
    # One block of the grid per command (empty: all of it): the grid, the report and the document stay the
    # whole study's, so a block run later adds its cells to the same table.
    only_tasks: list[int] = field(default_factory=list)
    only_seeds: list[int] = field(default_factory=list)
    # The harness's sampler seeding (libero_eval.protocol.NOISE_SEEDINGS). Another value than "chunk" evaluates
    # the same trained policies again, into episodes-noise-<value>/ and report-noise-<value>/ beside the default's.
    noise_seeding: str = "chunk"
    # The simulator's camera resolution in evaluation (None: the harness's default, OFT's 256 px). A policy that
    # reads images should see frames rendered as its training frames were (the scripted demos: 128 px).
    eval_resolution: int | None = None
    exploratory: bool = False  # a grid added after seeing results: the document titles its comparisons so

    def __post_init__(self) -> None:
        if not self.tasks or len(set(self.tasks)) != len(self.tasks):
            raise ValueError(f"closed_loop.tasks: expected distinct task ids, got {self.tasks}")
        if not set(self.only_tasks) <= set(self.tasks):
            raise ValueError(f"closed_loop.only_tasks: expected a subset of closed_loop.tasks {self.tasks}, "
                             f"got {self.only_tasks}")
        from vla_lie_head.contract import NOISE_SEEDINGS

        if self.noise_seeding not in NOISE_SEEDINGS:
            raise ValueError(f"closed_loop.noise_seeding: expected one of {NOISE_SEEDINGS}, got {self.noise_seeding!r}")
        if self.eval_resolution is not None and self.eval_resolution < 1:  # the loader checks the type
            raise ValueError(f"closed_loop.eval_resolution: expected a positive int (pixels) or null, "
                             f"got {self.eval_resolution!r}")
        if self.trials_per_task < 1 or self.eval_workers < 1:
            raise ValueError("closed_loop.trials_per_task and closed_loop.eval_workers must be >= 1")


@dataclass
class ExperimentConfig:
    name: str = "cpu_synthetic"
    mode: str = "synthetic"
    heads: list[str] = field(default_factory=lambda: list(DEFAULT_HEADS))
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    runs_dir: str = "runs/experiment"
    output_dir: str = "results"
    docs_path: str | None = "docs/results.md"
    parallel_jobs: int = 2
    synthetic: SyntheticStudyConfig = field(default_factory=SyntheticStudyConfig)
    libero: LiberoStudyConfig = field(default_factory=LiberoStudyConfig)
    closed_loop: ClosedLoopConfig = field(default_factory=ClosedLoopConfig)  # mode "libero_closed_loop"
    # mode "study": the geometry study (vla_lie_head/study), configured by this YAML; ``study`` holds
    # updates merged into it (e.g. ``--set study.seeds=[0,1]``); heads/seeds/dirs above are then unused
    study_config: str = "configs/study.yaml"
    study: dict = field(default_factory=dict)
    cluster: ClusterConfig = field(default_factory=ClusterConfig)  # engine slurm: mode "study", one array task per run

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"experiment.mode: {self.mode!r}, expected one of {list(MODES)}")
        unknown = sorted(set(self.heads) - set(HEADS))
        if unknown or not self.heads:
            raise ValueError(f"experiment.heads: unknown {unknown}; expected a non-empty subset of {list(HEADS)}")
        if not self.seeds or len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"experiment.seeds: expected distinct training seeds, got {self.seeds}")
        if self.parallel_jobs < 1:
            raise ValueError(f"experiment.parallel_jobs must be >= 1, got {self.parallel_jobs}")
        if self.cluster.on_slurm and self.mode != "study":
            raise ValueError(f"--cluster slurm runs the geometry study (mode study), not mode {self.mode!r}; for "
                             "LIBERO-Long submit the printed commands with vla-finetune / vla-eval --cluster slurm")


def load_experiment_config(path: str | Path | None, overrides: list[str] | None = None) -> ExperimentConfig:
    data = load_yaml(path) if path else {}
    apply_overrides(data, list(overrides or []), ExperimentConfig)
    return from_dict(ExperimentConfig, data, str(path) if path else "the experiment defaults")
