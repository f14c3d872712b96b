"""The training configuration: one dataclass tree, built from YAML + ``--head`` + ``key.sub=value`` overrides.

Order of precedence (later wins): the dataclass defaults, the YAML file, the head chosen with ``--head``
(its registered default head config, then the YAML's ``heads.<name>`` section), the ``--seed`` flag,
then the command-line overrides. The resolved config is written into the run directory so that a run
can always be repeated from what it saved.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from vla_lie_head.data.dataset import LiberoDataConfig
from vla_lie_head.heads import HEAD_CONFIGS, HEADS, head_config_from_dict
from vla_lie_head.utils.config import apply_overrides, from_dict, load_yaml, to_dict

DEFAULT_CONFIG = Path(__file__).resolve().parents[2] / "configs" / "default.yaml"
MIXED_PRECISION = ("no", "bf16", "fp16")


@dataclass
class LoaderConfig:
    """How the data package's datasets are served to the loop (the datasets themselves: ``data``)."""

    make_demo_if_missing: bool = True  # build the small synthetic demo dataset at data.data_dir on first use
    num_workers: int = 0
    prefetch_factor: int = 4  # batches per worker (with num_workers > 0)
    max_val_samples: int | None = 256  # validation subsample (evenly spaced timesteps), None = all

    def __post_init__(self) -> None:
        if self.num_workers < 0:
            raise ValueError(f"loader.num_workers must be >= 0, got {self.num_workers}")
        if self.max_val_samples is not None and self.max_val_samples < 1:
            raise ValueError(f"loader.max_val_samples must be >= 1 or null, got {self.max_val_samples}")


@dataclass
class OptimConfig:
    """AdamW with OFT's step decay (x ``decay_factor`` once, at ``num_steps_before_decay``)."""

    lr: float = 5e-4
    weight_decay: float = 0.0
    betas: tuple[float, float] = (0.9, 0.999)
    warmup_steps: int = 0
    num_steps_before_decay: int = 100_000
    decay_factor: float = 0.1
    max_grad_norm: float | None = None
    batch_size: int = 8  # per process (per GPU); the global batch is batch_size x processes x accumulation
    grad_accumulation_steps: int = 1
    max_steps: int = 150_000  # optimizer steps
    mixed_precision: str = "no"  # "no" | "bf16" (| "fp16"), applied by accelerate

    def __post_init__(self) -> None:
        if self.mixed_precision not in MIXED_PRECISION:
            raise ValueError(f"optim.mixed_precision must be one of {MIXED_PRECISION}, got {self.mixed_precision!r}")
        for name in ("batch_size", "grad_accumulation_steps", "max_steps"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"optim.{name} must be >= 1, got {getattr(self, name)}")
        if self.lr <= 0:
            raise ValueError(f"optim.lr must be > 0, got {self.lr}")
        if self.warmup_steps < 0 or self.num_steps_before_decay < 0:
            raise ValueError("optim.warmup_steps and optim.num_steps_before_decay must be >= 0")


@dataclass
class RunConfig:
    """Logging, validation and checkpointing."""

    output_dir: str = "runs"
    run_name: str | None = None  # default: "<head>-seed<seed>"
    log_every: int = 10
    eval_every: int = 0  # 0: validate at step 0 and at the end only
    val_batch_size: int = 16  # per process
    val_num_sampling_steps: int | None = None  # score heads: sampler steps at validation (None: head default)
    save_every: int = 10_000  # 0: no intermediate checkpoints (the end still gets one)
    keep_last: int = 3  # completed checkpoints kept (older ones are deleted after a new one is complete)
    save_frozen_weights: bool = False  # False: checkpoints hold only trainable weights + buffers (LoRA runs)
    tensorboard: bool = True  # when the tensorboard package is installed
    progress_bar: bool = True
    log_sample_ids: bool = False  # write the sample indices of every step into metrics.jsonl (tests, audits)
    num_threads: int | None = None  # torch intra-op threads per process (None: torch's default)

    def __post_init__(self) -> None:
        if self.keep_last < 1:
            raise ValueError(f"run.keep_last must be >= 1, got {self.keep_last}")
        for name in ("log_every", "eval_every", "save_every"):
            if int(getattr(self, name)) < 0:
                raise ValueError(f"run.{name} must be >= 0, got {getattr(self, name)}")
        if self.num_threads is not None and self.num_threads < 1:
            raise ValueError(f"run.num_threads must be >= 1 or null, got {self.num_threads}")


def _policy_config_cls():
    # Imported when a config is built, not with this module: vla_lie_head.policy loads the backbone
    # (transformers, timm: seconds), which the commands' --help does not need.
    from vla_lie_head.policy import PolicyConfig

    return PolicyConfig


@dataclass
class TrainConfig:
    """Everything a training run needs; ``policy`` is the :class:`PolicyConfig` saved with the policy."""

    policy: Any = None  # PolicyConfig (typed loosely to keep this module importable without the backbone)
    data: Any = None  # vla_lie_head.data.LiberoDataConfig; image_size, chunk_size and seed follow the policy/run
    loader: LoaderConfig = field(default_factory=LoaderConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    run: RunConfig = field(default_factory=RunConfig)
    seed: int = 7
    heads: dict = field(default_factory=dict)  # per-head overrides of policy.head, applied by select_head

    def __post_init__(self) -> None:
        cls = _policy_config_cls()
        if self.policy is None:
            self.policy = cls()
        elif isinstance(self.policy, dict):
            self.policy = from_dict(cls, self.policy, "policy")
        data_cls = _data_config_cls()
        if self.data is None or isinstance(self.data, dict):
            d = dict(self.data or {})
            # What the model fixes, the data follows; an explicit different value is a contradiction.
            for key, value in (("image_size", self.policy.image_size), ("chunk_size", self.policy.chunk_size),
                               ("center_crop", self.policy.center_crop), ("seed", self.seed),
                               ("observation", self.policy_observation)):
                d.setdefault(key, value)
            self.data = from_dict(data_cls, d, "data")
        if self.data.observation != self.policy_observation:
            raise ValueError(f"data.observation is {self.data.observation!r} but policy.backbone "
                             f"{self.policy.backbone.name!r} reads {self.policy_observation!r}; leave data.observation "
                             "unset (it follows the policy)")
        for key, want in (("image_size", self.policy.image_size), ("chunk_size", self.policy.chunk_size)):
            if getattr(self.data, key) != want:
                raise ValueError(f"data.{key} is {getattr(self.data, key)} but the policy needs {want}; "
                                 f"leave data.{key} unset (it follows the policy)")
        if abs(self.data.augmentation.crop_area - self.policy.crop_area) > 1e-12:
            raise ValueError(
                f"data.augmentation.crop_area ({self.data.augmentation.crop_area}) != policy.crop_area "
                f"({self.policy.crop_area}): training crops and evaluation's center crop must have the same area"
            )
        unknown = sorted(set(self.heads) - set(registered_heads()))
        if unknown:
            raise KeyError(f"heads: unknown head(s) {unknown}; registered heads are {registered_heads()}")

    @property
    def head_name(self) -> str:
        return self.policy.head_name

    @property
    def policy_observation(self) -> str:
        """What the policy's backbone reads: ``state`` for the privileged-state encoder, else ``images``."""
        return "state" if self.policy.backbone.is_state_encoder else "images"

    @property
    def run_dir(self) -> Path:
        name = self.run.run_name or f"{self.head_name}-seed{self.seed}"
        return Path(self.run.output_dir) / name


def _data_config_cls():
    return LiberoDataConfig


def registered_heads() -> list[str]:
    return sorted(HEADS)


def default_head_config(name: str) -> dict[str, Any]:
    """The registered default config of head ``name`` as a plain dict (with its ``name``)."""
    if name not in registered_heads():
        raise KeyError(f"--head {name!r}: unknown head; registered heads are {registered_heads()}")
    cfg = head_config_from_dict({"name": name})
    d = to_dict(cfg) if dataclasses.is_dataclass(cfg) else dict(cfg)
    d["name"] = name
    return d


def _deep_update(base: dict, extra: dict) -> dict:
    for k, v in extra.items():
        if isinstance(v, dict) and isinstance(base.get(k), dict):
            _deep_update(base[k], v)
        else:
            base[k] = copy.deepcopy(v)
    return base


def select_head(data: dict[str, Any], head: str | None) -> dict[str, Any]:
    """Set ``policy.head`` in the raw config dict: the head's registered defaults, then ``heads.<head>``.

    With ``head=None`` the file's own ``policy.head`` stays (its ``name`` must be set there).
    A ``policy.head`` block in the file whose name differs from ``head`` is replaced, not merged:
    fields of one head are usually meaningless for another.
    """
    policy = data.setdefault("policy", {})
    file_head = dict(policy.get("head") or {})
    name = head or file_head.get("name")
    if name is None:
        raise KeyError(f"config: no head chosen; pass --head {{{','.join(registered_heads())}}} or set policy.head.name")
    merged = default_head_config(str(name))
    if file_head.get("name") == name:
        _deep_update(merged, file_head)
    _deep_update(merged, dict((data.get("heads") or {}).get(name) or {}))
    merged["name"] = name
    policy["head"] = merged
    return data


def _float_fields(cls: type) -> tuple[set[str], dict[str, type]]:
    """Names of ``cls``'s float fields, and its dataclass-typed fields (for recursion)."""
    import types
    import typing

    floats, nested = set(), {}
    for name, tp in typing.get_type_hints(cls).items():
        args = set(typing.get_args(tp)) if typing.get_origin(tp) in (typing.Union, types.UnionType) else {tp}
        args.discard(type(None))
        if float in args:
            floats.add(name)
        dc = [a for a in args if dataclasses.is_dataclass(a)]
        if len(dc) == 1:
            nested[name] = dc[0]
    return floats, nested


def _coerce_floats(data: Any, cls: type) -> None:
    """YAML 1.1 reads ``1e-4`` (no dot) as a string; turn such strings into floats where a float is expected."""
    if not isinstance(data, dict):
        return
    floats, nested = _float_fields(cls)
    for key, value in data.items():
        if key in floats and isinstance(value, str):
            try:
                data[key] = float(value)
            except ValueError:
                pass  # left for the dataclass to reject with its own message
        elif key in nested:
            _coerce_floats(value, nested[key])


def _coerce_config_numbers(data: dict[str, Any]) -> None:
    sections = {"policy": _policy_config_cls(), "data": _data_config_cls(), "loader": LoaderConfig,
                "optim": OptimConfig, "run": RunConfig}
    for name, cls in sections.items():
        _coerce_floats(data.get(name), cls)
    head = (data.get("policy") or {}).get("head")
    if isinstance(head, dict) and head.get("name") in HEAD_CONFIGS:
        _coerce_floats(head, HEAD_CONFIGS[head["name"]])


def build_train_config(
    config_path: str | Path | None = None,
    head: str | None = None,
    overrides: list[str] | None = None,
    seed: int | None = None,
) -> TrainConfig:
    """YAML (default: ``configs/default.yaml``) + head + seed + overrides -> a validated :class:`TrainConfig`."""
    path = Path(config_path) if config_path is not None else DEFAULT_CONFIG
    data = load_yaml(path)
    if seed is not None:
        data["seed"] = int(seed)
    overrides = list(overrides or [])
    head_override = [o for o in overrides if o.split("=", 1)[0].strip() == "policy.head.name"]
    if head_override:
        raise ValueError("override policy.head.name: pick the head with --head so that its defaults apply")
    # `heads.<name>.*` overrides must land before the head is chosen (they tune its defaults);
    # `policy.head.*` overrides after, so that they win over both
    keys = [o.split("=", 1)[0].strip() for o in overrides]
    sections = {"policy": _policy_config_cls(), "data": _data_config_cls()}  # typed loosely in TrainConfig
    apply_overrides(data, [o for o, k in zip(overrides, keys) if k.startswith("heads.")])
    select_head(data, head)
    apply_overrides(data, [o for o, k in zip(overrides, keys) if not k.startswith("heads.")], TrainConfig, sections)
    _coerce_config_numbers(data)
    source = f"{path} with the overrides" if overrides or seed is not None else f"{path}"
    try:
        cfg = from_dict(TrainConfig, data, f"{path}", _root=source)
    except TypeError as e:  # a dataclass got a wrongly typed or nested value
        raise ValueError(f"{path}: invalid config ({e})") from e
    head_config_from_dict(cfg.policy.head, "policy.head")  # the head's fields are checked now, not at build time
    return cfg


def config_to_yaml(cfg: TrainConfig) -> str:
    return yaml.safe_dump(to_dict(cfg), sort_keys=False)


def config_from_yaml_text(text: str, where: str = "train_config.yaml") -> TrainConfig:
    return from_dict(TrainConfig, yaml.safe_load(text), where)


def config_differences(a: TrainConfig, b: TrainConfig, prefix: str = "") -> list[str]:
    """Dotted keys whose values differ between two configs (used to warn when a resume changes the recipe)."""
    da, db = to_dict(a), to_dict(b)
    out: list[str] = []

    def walk(x: Any, y: Any, key: str) -> None:
        if isinstance(x, dict) and isinstance(y, dict):
            for k in sorted(set(x) | set(y)):
                walk(x.get(k), y.get(k), f"{key}.{k}" if key else k)
        elif x != y:
            out.append(key)

    walk(da, db, prefix)
    return out
