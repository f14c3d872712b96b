"""The policy directory: the one module that knows its files, writes it atomically and checks it.

A policy directory holds

* ``config.json``: ``{"format_version": 1, <metadata>..., "policy": <PolicyConfig as a dict>}``;
* ``model.safetensors``: the adapter's (``adapter.*``) and the head's (``head.*``) tensors;
* ``dataset_statistics.json``: the normalization statistics (OFT's structure, ``DatasetStatistics``);
* the backbone's own files, written and checked by ``vla_lie_head.backbone.persistence``.

Everything else (the policy, the evaluation harness, the experiment) asks this module for paths and
contents, so the layout is written down once. Nothing here builds a model: :func:`read_policy_dir` gives
the parts from which ``VLAPolicy.from_pretrained`` builds one.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, save_file

from vla_lie_head.normalization import DatasetStatistics
from vla_lie_head.utils.atomic import write_directory_atomically
from vla_lie_head.utils.finite import check_finite_tensors

CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"
STATS_FILE = "dataset_statistics.json"  # the same name as the data's statistics cache (data/statistics.py)
POLICY_FILES = (CONFIG_FILE, WEIGHTS_FILE, STATS_FILE)
POLICY_FORMAT_VERSION = 1
WEIGHT_PREFIXES = ("adapter.", "head.")


def config_path(directory: str | Path) -> Path:
    return Path(directory) / CONFIG_FILE


def weights_path(directory: str | Path) -> Path:
    return Path(directory) / WEIGHTS_FILE


def stats_path(directory: str | Path) -> Path:
    return Path(directory) / STATS_FILE


def is_policy_dir(directory: str | Path) -> bool:
    """Whether every file of a finished policy directory is there (a training run's ``done`` test)."""
    return all((Path(directory) / name).is_file() for name in POLICY_FILES)


def check_policy_dir(directory: str | Path) -> dict[str, Any]:
    """A clear error for a missing directory or file before any model code runs; returns ``config.json``."""
    path = Path(directory)
    if not path.is_dir():
        raise FileNotFoundError(f"policy directory not found: {path}")
    missing = [f for f in POLICY_FILES if not (path / f).is_file()]
    if missing:
        raise FileNotFoundError(f"policy directory {path} is missing {missing} (a policy directory holds "
                                f"{list(POLICY_FILES)})")
    try:
        meta = json.loads(config_path(path).read_text())
    except ValueError as err:
        raise ValueError(f"{config_path(path)}: not valid JSON ({err})") from None
    if not isinstance(meta, dict) or not isinstance(meta.get("policy"), dict):
        raise KeyError(f"{config_path(path)}: no 'policy' section; not a vla-lie-head policy directory")
    return meta


def head_name(meta: dict[str, Any]) -> str | None:
    """The head named in a ``config.json`` (old directories: a dict; the name is there either way)."""
    head = (meta.get("policy") or {}).get("head") if isinstance(meta.get("policy"), dict) else None
    return head.get("name") if isinstance(head, dict) else None


def training_seed(meta: dict[str, Any]) -> int | None:
    """The training seed recorded in a ``config.json``'s metadata, if any."""
    for section in (meta, meta.get("training") or {}, meta.get("train") or {}):
        if isinstance(section, dict):
            for key in ("training_seed", "seed"):
                if isinstance(section.get(key), int):
                    return section[key]
    return None


@dataclass
class PolicyFiles:
    """What a policy directory holds, read but not built into a model."""

    directory: Path
    meta: dict[str, Any]  # config.json as a whole
    stats: DatasetStatistics
    state: dict[str, torch.Tensor]  # model.safetensors

    @property
    def policy_section(self) -> dict[str, Any]:
        return self.meta["policy"]

    def weights_with_prefix(self, prefix: str) -> dict[str, torch.Tensor]:
        return {k[len(prefix):]: v for k, v in self.state.items() if k.startswith(prefix)}


def read_policy_dir(directory: str | Path) -> PolicyFiles:
    """Check and read the policy's own files; an unexpected tensor name is an error naming the file."""
    directory = Path(directory)
    meta = check_policy_dir(directory)
    stats = DatasetStatistics.load(stats_path(directory))
    state = load_file(str(weights_path(directory)))
    check_finite_tensors(state, weights_path(directory))
    extra = sorted(k for k in state if not k.startswith(WEIGHT_PREFIXES))
    if extra:
        raise KeyError(f"{weights_path(directory)}: unexpected tensors {extra}")
    return PolicyFiles(directory, meta, stats, state)


def write_policy_dir(directory: str | Path, policy_section: dict[str, Any], state: dict[str, torch.Tensor],
                     stats: DatasetStatistics, write_extra: Callable[[Path], None] | None = None,
                     metadata: dict[str, Any] | None = None) -> Path:
    """Write a policy directory atomically (a crash mid-write leaves any older copy intact).

    ``write_extra(tmp)`` adds further files (the backbone's); ``metadata`` (JSON-able, e.g.
    ``{"training_seed": 3}``) is stored beside the config for provenance and ignored when loading.
    """
    bad = sorted(k for k in state if not k.startswith(WEIGHT_PREFIXES))
    if bad:
        raise ValueError(f"write_policy_dir: tensor names must start with {WEIGHT_PREFIXES}, got {bad}")

    def write(tmp: Path) -> None:
        meta = {"format_version": POLICY_FORMAT_VERSION, **(metadata or {}), "policy": policy_section}
        config_path(tmp).write_text(json.dumps(meta, indent=2))
        save_file(state, str(weights_path(tmp)))
        if write_extra is not None:
            write_extra(tmp)
        stats.save(stats_path(tmp))

    return write_directory_atomically(directory, write)
