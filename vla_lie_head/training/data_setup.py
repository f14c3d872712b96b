"""The data package, as the training loop needs it: datasets, statistics, and the two loaders.

The data package owns the samples and their order (``EpochSampler``: a pure function of seed and
epoch, with a per-sample augmentation seed, so skipping batches on resume gives the same pixels). This
module only decides batch sizes for ``accelerate``'s ``split_batches`` mode and subsamples validation.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from vla_lie_head.data import ensure_demo_dataset
from vla_lie_head.data.dataset import LiberoDataConfig, LiberoDataset
from vla_lie_head.data.dataset import build_datasets as _build_datasets
from vla_lie_head.data.loader import make_dataloader
from vla_lie_head.normalization import DatasetStatistics

from .config import TrainConfig

DEMO_DATA_DIR = LiberoDataConfig.data_dir  # the default data_dir: the only place the demo set is generated


def ensure_data(cfg: TrainConfig, say: Callable[[str], None] = print) -> Path:
    """The data directory, after building the demo dataset there if it is the default one and empty.

    Only the default location (``data/demo``) is filled with the synthetic demo dataset: a mistyped
    ``data.data_dir`` must not silently train on freshly generated synthetic data. When it is
    generated, ``say`` is told so, and where.
    """
    root = Path(cfg.data.data_dir)
    if (root.is_dir() and any(root.glob("*.hdf5"))) or (root.is_file() and root.suffix == ".hdf5"):
        return root  # a directory of demo files, or one file (one task's demos)
    default = Path(DEMO_DATA_DIR)
    if os.path.normpath(root) != os.path.normpath(default):
        hint = "; scripts/make_demo_dataset.py --out DIR writes the synthetic demo dataset anywhere"
        raise FileNotFoundError(
            f"data.data_dir={root}: {'no *.hdf5 demonstration files there' if root.is_dir() else 'no such directory'}"
            f" (the synthetic demo dataset is generated on first use only at the default {DEMO_DATA_DIR}{hint})"
        )
    if not cfg.loader.make_demo_if_missing:
        raise FileNotFoundError(
            f"data.data_dir={root}: no *.hdf5 demonstration files (and loader.make_demo_if_missing is false)"
        )
    say(f"[finetune] data.data_dir={root} holds no demonstrations: generating the synthetic demo dataset "
        f"(SE(3) reaching tasks in LIBERO's file schema, not LIBERO) at {root.resolve()} ...")
    ensure_demo_dataset(root)
    say(f"[finetune] synthetic demo dataset written: {len(list(root.glob('*.hdf5')))} files in {root.resolve()}")
    return root


class EvenSubset(Dataset):
    """``n`` evenly spaced items of a dataset; keys may be ints or the sampler's ``(index, seed)`` tuples."""

    def __init__(self, base: Dataset, n: int):
        total = len(base)  # type: ignore[arg-type]
        self.base = base
        self.indices = np.unique(np.linspace(0, total - 1, num=min(n, total)).round().astype(np.int64)).tolist()

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, key: Any) -> dict[str, Any]:
        if isinstance(key, (tuple, list)):
            return self.base[(self.indices[int(key[0])], key[1])]
        return self.base[self.indices[int(key)]]


def build_datasets(cfg: TrainConfig, say: Callable[[str], None] = print
                   ) -> tuple[LiberoDataset, Dataset | None, DatasetStatistics]:
    """``(train, val or None, statistics)``; validation is subsampled to ``loader.max_val_samples``."""
    ensure_data(cfg, say)
    train, val, stats = _build_datasets(cfg.data)
    if val is not None and cfg.loader.max_val_samples is not None and len(val) > cfg.loader.max_val_samples:
        val = EvenSubset(val, cfg.loader.max_val_samples)
    return train, val, stats


def fit_policy_to_data(policy: Any, train_ds: LiberoDataset) -> Any:
    """The policy config with the privileged-state encoder's objects (and input size) taken from the data.

    A config that names its objects must name the data's, in the data's order (a policy reads one layout)."""
    backbone = policy.backbone
    if not backbone.is_state_encoder:
        return policy
    from vla_lie_head.contract import OBJECT_POSE_DIM, PROPRIO_DIM

    objects = list(train_ds.records[0].objects)
    if backbone.state_objects and list(backbone.state_objects) != objects:
        raise ValueError(f"policy.backbone.state_objects {list(backbone.state_objects)} != the data's objects "
                         f"{objects} ({train_ds.records[0].file}); leave it unset (it follows the data)")
    fitted = dataclasses.replace(backbone, state_objects=objects,
                                 proprio_dim=PROPRIO_DIM + OBJECT_POSE_DIM * len(objects))
    return dataclasses.replace(policy, backbone=fitted)


def build_loaders(cfg: TrainConfig, num_processes: int, train_ds: Dataset,
                  val_ds: Dataset | None) -> tuple[DataLoader, DataLoader | None]:
    """Loaders of *global* batches (``split_batches``: each process takes its slice).

    Training drops the last short batch so every step has the same global batch on every process count.
    """
    global_bs = cfg.optim.batch_size * num_processes
    if len(train_ds) < global_bs:  # type: ignore[arg-type]
        raise ValueError(
            f"the training split has {len(train_ds)} samples, fewer than one global batch of {global_bs} "
            f"(optim.batch_size={cfg.optim.batch_size} x {num_processes} processes)"
        )
    common = dict(num_workers=cfg.loader.num_workers, prefetch_factor=cfg.loader.prefetch_factor,
                  pin_memory=torch.cuda.is_available())
    train_loader = make_dataloader(train_ds, global_bs, shuffle=True, seed=cfg.seed, drop_last=True, **common)
    val_loader = None
    if val_ds is not None and len(val_ds) > 0:  # type: ignore[arg-type]
        val_loader = make_dataloader(val_ds, cfg.run.val_batch_size * num_processes, shuffle=False,
                                     seed=cfg.seed, drop_last=False, **common)
    # A DataLoader draws a worker base seed from the *global* torch RNG each time an iterator starts;
    # a resumed run starts one more iterator than an uninterrupted one, which would shift the model's
    # noise stream. A dedicated generator keeps the global stream to the model alone.
    for loader in (train_loader, val_loader):
        if loader is not None:
            loader.generator = torch.Generator().manual_seed(cfg.seed)
    return train_loader, val_loader
