"""LIBERO demonstrations as training samples: two upright images, proprio, instruction, action chunk.

A sample at timestep ``t`` of a demo of length ``T``:

* ``images``: uint8 ``(2, 3, S, S)``, agentview then wrist, flipped upright (``[::-1, ::-1]``), cropped
  (training: OFT's random 90%-area crop + colour jitter per image; otherwise the 90%-area center crop
  that the policy also applies at evaluation, or no crop with ``center_crop=False``) and resized to ``S``;
* ``proprio``: float32 ``(8,)`` raw = ``obs/ee_states[t]`` (pos 3 + axis-angle 3) ++ ``obs/gripper_states[t]``;
  with ``observation="state"`` followed by every free object's pose (9 each, ``object_state.py``), and no
  ``images``;
* ``actions``: float32 ``(H, 7)`` raw = ``a_t .. a_{t+H-1}``. Episode ends (``episode_end``): ``pad`` starts a
  sample at every step and pads past the end by repeating ``a_{T-1}``; ``oft`` starts none in the last
  ``H - 1`` steps, so no chunk is ever padded. The latter is OFT's rule: its RLDS ``chunk_act_obs`` keeps
  ``effective_traj_len = T - future_action_window_size`` starts with ``future_action_window_size = H - 1``
  (its index clamp to ``T - 1`` then never bites);
* ``instruction`` and metadata ``file``, ``demo``, ``timestep``, ``index``.

HDF5 files are opened lazily, once per process (so each DataLoader worker has its own handles; handles
are never used across a fork), and images are read per sample: the dataset is never held in memory.
"""

from __future__ import annotations

import logging
import os
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Sequence

import h5py
import numpy as np
import torch
from torch.utils.data import Dataset

from vla_lie_head import processor as _processor  # a module import: processor imports data.transforms
from vla_lie_head.contract import DEFAULT_SHAPES
from vla_lie_head.normalization import DatasetStatistics

from .schema import ACTION_KEYS, IMAGE_KEYS, RELEASED_PAIRINGS, DemoRecord, find_hdf5_files, scan_files
from .statistics import load_or_compute_statistics
from .transforms import AugmentConfig, to_channels_first

log = logging.getLogger(__name__)

EPISODE_ENDS = ("pad", "oft")
# "images": both camera frames + the robot proprio (the VLA); "state": no frames, the robot proprio followed by
# every free object's pose read from the stored simulator states (data/object_state.py; issue 23's condition a)
OBSERVATIONS = ("images", "state")


@dataclass
class LiberoDataConfig:
    """Where the demos are and how samples are made (build with ``utils.config.from_dict``)."""

    data_dir: str = "data/demo"
    image_size: int = DEFAULT_SHAPES.image_size  # training sets both from the policy (TrainConfig)
    chunk_size: int = DEFAULT_SHAPES.chunk_size
    val_fraction: float = 0.1
    split_seed: int = 0
    augment: bool = True          # training split only
    center_crop: bool = True      # non-augmented samples: the eval-time center crop (crop_area)
    augmentation: AugmentConfig = field(default_factory=AugmentConfig)
    skip_bad_demos: bool = False
    dataset_name: str | None = None   # key in dataset_statistics.json; default: the directory name
    stats_dir: str | None = None      # default: next to the data
    seed: int = 0                     # augmentation seed
    episode_end: str = "pad"          # "pad" (every start, last action repeated) | "oft" (no start in the last H-1)
    released_pairing: str = "refuse"  # LIBERO's released files: "refuse" | "shift" | "as_stored" (schema.py)
    observation: str = "images"       # "images" | "state" (OBSERVATIONS); training sets it from the policy
    action_key: str = "actions"       # the labels: "actions" | "expert_actions" (a DART recording; schema.ACTION_KEYS)

    def __post_init__(self) -> None:
        if self.image_size < 8:
            raise ValueError(f"LiberoDataConfig.image_size must be >= 8, got {self.image_size}")
        if self.chunk_size < 1:
            raise ValueError(f"LiberoDataConfig.chunk_size must be >= 1, got {self.chunk_size}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"LiberoDataConfig.val_fraction must be in [0, 1), got {self.val_fraction}")
        if self.episode_end not in EPISODE_ENDS:
            raise ValueError(f"LiberoDataConfig.episode_end must be one of {EPISODE_ENDS}, got {self.episode_end!r}")
        if self.released_pairing not in RELEASED_PAIRINGS:
            raise ValueError(f"LiberoDataConfig.released_pairing must be one of {RELEASED_PAIRINGS}, got "
                             f"{self.released_pairing!r}")
        if self.observation not in OBSERVATIONS:
            raise ValueError(f"LiberoDataConfig.observation must be one of {OBSERVATIONS}, got {self.observation!r}")
        if self.action_key not in ACTION_KEYS:
            raise ValueError(f"LiberoDataConfig.action_key must be one of {ACTION_KEYS}, got {self.action_key!r}")
        if isinstance(self.augmentation, dict):
            self.augmentation = AugmentConfig(**self.augmentation)

    @property
    def object_poses(self) -> bool:
        return self.observation == "state"

    @classmethod
    def for_policy(cls, policy: Any, **fields: Any) -> "LiberoDataConfig":
        """A data config whose chunk length, image size and crop follow ``policy`` (a ``PolicyConfig``)."""
        aug = fields.pop("augmentation", None) or AugmentConfig()
        return cls(image_size=policy.image_size, chunk_size=policy.chunk_size, center_crop=policy.center_crop,
                   augmentation=replace(aug, crop_area=policy.crop_area), **fields)


def split_demos(records: Sequence[DemoRecord], val_fraction: float,
                seed: int) -> tuple[list[DemoRecord], list[DemoRecord]]:
    """Split by demo, per file (every task in both parts), deterministically from ``seed``.

    Each file gives ``round(val_fraction * n)`` demos to validation, at least one when
    ``val_fraction > 0`` and the file has two or more demos.
    """
    by_file: dict[str, list[DemoRecord]] = {}
    for r in records:
        by_file.setdefault(r.file, []).append(r)
    train, val = [], []
    for i, f in enumerate(sorted(by_file)):
        demos = by_file[f]
        n_val = int(round(val_fraction * len(demos)))
        if val_fraction > 0 and n_val == 0 and len(demos) >= 2:
            n_val = 1
        rng = np.random.default_rng([seed, i, len(demos)])
        chosen = set(rng.permutation(len(demos))[:n_val].tolist())
        for j, r in enumerate(demos):
            (val if j in chosen else train).append(r)
    return train, val


@contextmanager
def _one_thread():
    """Per-sample image ops are too small to gain from intra-op threads, and on a busy CPU their
    barriers stall (measured: 570 ms instead of 4 ms per 224-px sample with 2 threads on a loaded 2-core
    machine). Workers already run single-threaded; this covers ``num_workers=0``."""
    n = torch.get_num_threads()
    if n == 1:
        yield
        return
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(n)


def sample_seed(base: int, epoch: int, index: int) -> int:
    """The augmentation seed of one sample: a pure function of (seed, epoch, index), not of the worker."""
    return int(np.random.SeedSequence([base & 0xFFFFFFFF, epoch, index]).generate_state(1)[0])


class LiberoDataset(Dataset):
    """Map-style dataset over every timestep of ``records``.

    ``dataset[i]`` or ``dataset[(i, seed)]``: the tuple form (what :class:`~.loader.EpochSampler` yields)
    fixes the augmentation seed; the int form derives it from ``(cfg.seed, epoch, i)`` (``set_epoch``).
    """

    def __init__(self, records: Sequence[DemoRecord], cfg: LiberoDataConfig, train: bool):
        if not records:
            raise ValueError("LiberoDataset: no demos")
        self.records = list(records)
        self.cfg = cfg
        self.train = train
        self.augment = bool(train and cfg.augment)
        self.processor = _processor.PolicyProcessor(
            image_size=cfg.image_size, crop_area=cfg.augmentation.crop_area if cfg.center_crop else 1.0,
            augmentation=cfg.augmentation if self.augment else None)
        starts = np.array([self.num_starts(r.length) for r in self.records])
        if starts.sum() == 0:
            raise ValueError(f"LiberoDataset: episode_end={cfg.episode_end!r} leaves no sample (every demo is "
                             f"shorter than chunk_size={cfg.chunk_size})")
        if (starts == 0).any():
            log.warning("LiberoDataset: %d demo(s) shorter than chunk_size=%d give no sample (episode_end=oft)",
                        int((starts == 0).sum()), cfg.chunk_size)
        self._demo = np.repeat(np.arange(len(self.records)), starts)
        self._t = np.concatenate([np.arange(n) for n in starts])
        self.epoch = 0
        self._pid: int | None = None
        self._handles: dict[str, h5py.File] = {}
        self._stale: list[Any] = []

    def num_starts(self, length: int) -> int:
        """Sample starts of a demo of ``length`` steps under ``cfg.episode_end``."""
        if self.cfg.episode_end == "oft":
            return max(length - (self.cfg.chunk_size - 1), 0)
        return length

    def __len__(self) -> int:
        return int(self._demo.shape[0])

    @property
    def num_demos(self) -> int:
        return len(self.records)

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    # -- file handles: one set per process ---------------------------------------------------------
    def _file(self, path: str) -> h5py.File:
        pid = os.getpid()
        if self._pid != pid:
            # Inherited across fork: keep the parent's objects referenced (closing them here would close
            # the parent's HDF5 ids) and open fresh ones in this process.
            self._stale.append(self._handles)
            self._handles, self._pid = {}, pid
        fh = self._handles.get(path)
        if fh is None:
            fh = self._handles[path] = h5py.File(path, "r", locking=False)
        return fh

    def close(self) -> None:
        if self._pid == os.getpid():
            for fh in self._handles.values():
                fh.close()
        self._handles, self._pid = {}, None

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state.update(_handles={}, _pid=None, _stale=[])
        return state

    # -- samples ---------------------------------------------------------------------------------
    def chunk(self, record: DemoRecord, t: int) -> np.ndarray:
        """``a_t .. a_{t+H-1}``, the last action repeated past the episode end."""
        idx = np.minimum(np.arange(t, t + self.cfg.chunk_size), record.length - 1)
        return record.actions[idx]

    def read_images(self, record: DemoRecord, t: int) -> list[torch.Tensor]:
        """The two frames at ``t`` as upright uint8 ``(3, H, W)`` tensors (native resolution)."""
        grp = self._file(record.file)["data"][record.demo]
        return [to_channels_first(_processor.upright(grp[key][t])) for key in IMAGE_KEYS]

    def __getitem__(self, item) -> dict[str, Any]:
        index, seed = (item if isinstance(item, (tuple, list)) else
                       (item, sample_seed(self.cfg.seed, self.epoch, int(item))))
        index = int(index)
        if not 0 <= index < len(self):
            raise IndexError(f"LiberoDataset: index {index} out of range [0, {len(self)})")
        record = self.records[self._demo[index]]
        t = int(self._t[index])
        sample: dict[str, Any] = {}
        if not self.cfg.object_poses:  # the privileged-state condition reads no frame
            with _one_thread():
                frames = self.read_images(record, t)
                g = torch.Generator().manual_seed(int(seed)) if self.augment else None
                sample["images"] = self.processor.sample_images(frames, g)
        return {
            **sample,
            "proprio": torch.from_numpy(record.proprio[t].copy()),
            "actions": torch.from_numpy(self.chunk(record, t)),
            "instruction": record.instruction,
            "file": record.file,
            "demo": record.demo,
            "timestep": t,
            "index": index,
        }


def collate_batch(samples: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Samples -> the training batch: tensors stacked, ``instruction``/``file``/``demo`` as lists."""
    if not samples:
        raise ValueError("collate_batch: empty batch")
    images = {"images": torch.stack([s["images"] for s in samples])} if "images" in samples[0] else {}
    return {
        **images,
        "proprio": torch.stack([s["proprio"] for s in samples]),
        "actions": torch.stack([s["actions"] for s in samples]),
        "instruction": [s["instruction"] for s in samples],
        "file": [s["file"] for s in samples],
        "demo": [s["demo"] for s in samples],
        "timestep": torch.tensor([s["timestep"] for s in samples], dtype=torch.long),
        "index": torch.tensor([s["index"] for s in samples], dtype=torch.long),
    }


def build_datasets(cfg: LiberoDataConfig) -> tuple[LiberoDataset, LiberoDataset | None, DatasetStatistics]:
    """``(train, val or None, statistics)`` for the files in ``cfg.data_dir``.

    Statistics cover all kept demos (train and val), as OFT's do, and are cached next to the data.
    """
    files = find_hdf5_files(cfg.data_dir)
    records = scan_files(files, skip_bad_demos=cfg.skip_bad_demos, released_pairing=cfg.released_pairing,
                         object_poses=cfg.object_poses, images=not cfg.object_poses, action_key=cfg.action_key)
    name = cfg.dataset_name or Path(files[0]).resolve().parent.name
    options = {"observation": cfg.observation} if cfg.object_poses else {}  # the images key stays as it was
    if cfg.action_key != "actions":  # ... and so does the default labels' key
        options["action_key"] = cfg.action_key
    stats, cached = load_or_compute_statistics(records, files, name, cfg.stats_dir,
                                               skip_bad_demos=cfg.skip_bad_demos,
                                               released_pairing=cfg.released_pairing, **options)
    log.info("%s: %d demos, %d transitions (statistics %s)", cfg.data_dir, len(records),
             stats.num_transitions, "cached" if cached else "computed")
    train_r, val_r = split_demos(records, cfg.val_fraction, cfg.split_seed)
    if not train_r:
        raise ValueError(f"{cfg.data_dir}: val_fraction={cfg.val_fraction} leaves no training demos")
    train = LiberoDataset(train_r, cfg, train=True)
    val = LiberoDataset(val_r, cfg, train=False) if val_r else None
    return train, val, stats
