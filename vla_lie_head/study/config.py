"""The geometry study's configuration (dataclasses; YAML in ``configs/study.yaml``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vla_lie_head.utils.config import apply_overrides, from_dict, load_yaml

from .evaluate import EvalConfig
from .sampler_rule import SamplerRule
from .task_base import StudyTask
from .task_chunk import ChunkTask, ChunkTaskConfig
from .task_delta import DeltaTask, DeltaTaskConfig
from .task_keypose import KeyposeTask, KeyposeTaskConfig
from .train import TrainConfig

TASKS = ("delta", "keypose", "chunk")
STUDY_HEADS = ("l1", "euclidean", "lie", "so3xr3", "rotmat9", "rot6d")


@dataclass
class TaskConfigs:
    delta: DeltaTaskConfig = field(default_factory=DeltaTaskConfig)
    keypose: KeyposeTaskConfig = field(default_factory=KeyposeTaskConfig)
    chunk: ChunkTaskConfig = field(default_factory=ChunkTaskConfig)

    def build(self, name: str) -> StudyTask:
        return {"delta": DeltaTask, "keypose": KeyposeTask, "chunk": ChunkTask}[name](getattr(self, name))


@dataclass
class QuickConfig:
    """``--quick``: the same study, small enough for CI (<= 3 min on 2 cores)."""

    seeds: list[int] = field(default_factory=lambda: [0, 1])
    train_overrides: dict[str, Any] = field(default_factory=lambda: {"steps": 20, "eval_every": 10, "val_scenes": 8,
                                                                     "val_samples": 4, "pool_scenes": 1024})
    eval_overrides: dict[str, Any] = field(default_factory=lambda: {"test_scenes": 8, "test_truth": 8,
                                                                    "num_samples": 8, "cost_repeats": 2,
                                                                    "closed_loop_episodes": 8})


@dataclass
class AnalysisPlan:
    """The pre-registered analysis (written before the final runs; ``configs/study.yaml``).

    One primary metric per task; the primary comparisons, each a pair of heads or a family's best
    (``best_group`` / ``best_flat``: the family member with the lowest mean *validation* energy distance at the
    end of training -- the validation set, not the test set the comparison is scored on); Welch's t-test on the
    training-seed values; Holm's correction across every primary test of every task together. Everything else
    in the report is exploratory.
    """

    primary_metric: str = "energy_distance"
    comparisons: list[list[str]] = field(default_factory=lambda: [["lie", "euclidean"], ["lie", "so3xr3"],
                                                                  ["best_group", "best_flat"]])
    group_geometries: list[str] = field(default_factory=lambda: ["lie", "so3xr3"])
    flat_geometries: list[str] = field(default_factory=lambda: ["euclidean", "rotmat9", "rot6d"])
    tasks: list[str] | None = None  # None: every task of the study

    def __post_init__(self) -> None:
        for pair in self.comparisons:
            if len(pair) != 2 or pair[0] == pair[1]:
                raise ValueError(f"study.analysis.comparisons: each entry is two different heads, got {pair}")
            for h in pair:
                if h not in STUDY_HEADS and h not in ("best_group", "best_flat"):
                    raise ValueError(f"study.analysis.comparisons: unknown head {h!r}; expected one of "
                                     f"{list(STUDY_HEADS)} or best_group / best_flat")


@dataclass
class AblationConfig:
    """Variants of the score-head settings, run beside the study on some tasks, heads and seeds (issue 20,
    item 6). A variant is a dict of ``ScoreHeadConfig`` fields over ``head_settings.score``; ``variant_heads``
    restricts a variant to some heads (e.g. one whose two settings coincide for a geometry). The variant equal
    to the study's own settings (``same_as_study``) takes the study's runs of those seeds instead of new ones."""

    tasks: list[str] = field(default_factory=list)
    heads: list[str] = field(default_factory=list)
    seeds: list[int] = field(default_factory=list)
    variants: dict[str, dict[str, Any]] = field(default_factory=dict)
    variant_heads: dict[str, list[str]] = field(default_factory=dict)
    same_as_study: str | None = None

    def __post_init__(self) -> None:
        bad = sorted(set(self.variant_heads) - set(self.variants)) + (
            [self.same_as_study] if self.same_as_study and self.same_as_study not in self.variants else [])
        if bad:
            raise ValueError(f"study.ablation: {bad} name no variant; variants are {sorted(self.variants)}")


@dataclass
class StudyConfig:
    name: str = "geometry_study"
    tasks: list[str] = field(default_factory=lambda: list(TASKS))
    heads: list[str] = field(default_factory=lambda: list(STUDY_HEADS))
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2, 3, 4])
    parallel_jobs: int = 2
    runs_dir: str = "runs/study"
    output_dir: str = "results/study"
    docs_path: str | None = "docs/results.md"
    alpha: float = 0.05
    report_only: bool = False  # write the report from the finished runs, start none
    report_notes: list[str] = field(default_factory=list)  # extra notes for the report (e.g. how the runs went)
    train: TrainConfig = field(default_factory=TrainConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    head_settings: dict[str, Any] = field(default_factory=dict)  # {"l1": {...}, "score": {...}}
    # the score heads' sigma_max and prior by one rule (sampler_rule.py); null: head_settings say them
    sampler_rule: SamplerRule | None = None
    analysis: AnalysisPlan = field(default_factory=AnalysisPlan)
    ablation: AblationConfig | None = None
    floor_bank: int = 1024  # truth samples per test observation behind each geometry's floor (floors.py)
    task_configs: TaskConfigs = field(default_factory=TaskConfigs)
    quick: QuickConfig = field(default_factory=QuickConfig)

    def __post_init__(self) -> None:
        bad = sorted(set(self.tasks) - set(TASKS))
        if bad or not self.tasks:
            raise ValueError(f"study.tasks: unknown {bad}; expected a non-empty subset of {list(TASKS)}")
        bad = sorted(set(self.heads) - set(STUDY_HEADS))
        if bad or not self.heads:
            raise ValueError(f"study.heads: unknown {bad}; expected a non-empty subset of {list(STUDY_HEADS)}")
        if len(self.seeds) < 2 or len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"study.seeds: expected >= 2 distinct training seeds (the replicates), got {self.seeds}")
        sections = {"l1", "score"} | {f"score_{t}" for t in TASKS}
        unknown = sorted(set(self.head_settings) - sections)
        if unknown:
            raise ValueError(f"study.head_settings: unknown section(s) {unknown}; expected some of {sorted(sections)}")


def _merge(base: dict, extra: dict) -> dict:
    out = dict(base)
    for k, v in extra.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def load_study_config(path: str | Path | None, overrides: list[str] | None = None,
                      updates: dict[str, Any] | None = None) -> StudyConfig:
    """The YAML at ``path``, then ``updates`` (a nested dict) merged in, then ``key=value`` overrides.

    A file may start from another: ``base: study.yaml`` (relative to the file) is loaded first and the
    file's own keys merged over it (mappings merged key by key, everything else replaced), so a study that
    differs in one setting says only that setting."""
    data = _merge(_load_with_base(Path(path)) if path else {}, dict(updates or {}))
    apply_overrides(data, list(overrides or []))
    return from_dict(StudyConfig, data, f"{path or 'study'}")


def _load_with_base(path: Path, seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    """``path``'s YAML over its ``base`` chain (a cycle is an error naming the files)."""
    path = path.resolve()
    if path in seen:
        raise ValueError(f"{seen[0]}: the 'base' chain loops back to {path}")
    data = load_yaml(path) or {}
    base = data.pop("base", None)
    if base is None:
        return data
    if not isinstance(base, str):
        raise ValueError(f"{path}: 'base' must be a path to a study YAML, got {base!r}")
    base_path = path.parent / base
    if not base_path.is_file():
        raise FileNotFoundError(f"{path}: 'base' names {base_path}, which does not exist")
    return _merge(_load_with_base(base_path, seen + (path,)), data)
