"""OFT's normalization statistics over a set of demo files, cached next to the data.

Statistics are computed once over *all* transitions of all (kept) demos, whatever the train/val split,
as OFT does: per-step actions (mask: first 6 dims normalized, gripper left raw) and the 8-dim proprio.
The result is written as ``dataset_statistics.json`` (OFT's structure, via
:class:`vla_lie_head.normalization.DatasetStatistics`) beside a small ``dataset_statistics.key.json``
holding the cache key (file paths, sizes, mtimes, options); a changed key recomputes.
"""

from __future__ import annotations

import hashlib
import json
import logging
from pathlib import Path
from typing import Sequence

import numpy as np

from vla_lie_head.normalization import DatasetStatistics, DimensionStatistics
from vla_lie_head.policy_dir import STATS_FILE

from .schema import ACTION_DIM, DemoRecord

log = logging.getLogger(__name__)

STATS_FILENAME = STATS_FILE  # OFT's file name, the same in a policy directory
KEY_FILENAME = "dataset_statistics.key.json"
ACTION_MASK = np.array([True] * (ACTION_DIM - 1) + [False])   # OFT: gripper unnormalized


def compute_statistics(records: Sequence[DemoRecord], name: str) -> DatasetStatistics:
    """Statistics over every timestep of ``records`` (float64, as OFT)."""
    if not records:
        raise ValueError("compute_statistics: no demos")
    actions = np.concatenate([r.actions for r in records]).astype(np.float64)
    proprio = np.concatenate([r.proprio for r in records]).astype(np.float64)
    return DatasetStatistics(
        action=DimensionStatistics.from_samples(actions, mask=ACTION_MASK),
        proprio=DimensionStatistics.from_samples(proprio),
        num_transitions=int(actions.shape[0]),
        num_trajectories=len(records),
        name=name,
    )


def cache_key(files: Sequence[Path], **options) -> str:
    """Hash of the resolved file list, their sizes and mtimes, and the options that change the result."""
    entries = []
    for f in sorted(Path(p).resolve() for p in files):
        st = f.stat()
        entries.append([str(f), st.st_size, st.st_mtime_ns])
    blob = json.dumps({"files": entries, "options": options}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()


def load_or_compute_statistics(records: Sequence[DemoRecord], files: Sequence[Path], name: str,
                               cache_dir: str | Path | None = None,
                               **options) -> tuple[DatasetStatistics, bool]:
    """``(statistics, from_cache)``; ``cache_dir`` defaults to the directory of the first file.

    An unwritable directory only costs the cache (logged), never the run.
    """
    cache_dir = Path(cache_dir) if cache_dir is not None else Path(files[0]).resolve().parent
    key = cache_key(files, name=name, **options)
    stats_path, key_path = cache_dir / STATS_FILENAME, cache_dir / KEY_FILENAME
    if stats_path.is_file() and key_path.is_file():
        try:
            cached = json.loads(key_path.read_text()).get("key")
            if cached == key:
                return DatasetStatistics.load(stats_path, name=name), True
        except (ValueError, KeyError) as e:
            log.warning("%s: unreadable statistics cache (%s); recomputing", cache_dir, e)
    stats = compute_statistics(records, name)
    try:
        cache_dir.mkdir(parents=True, exist_ok=True)
        stats.save(stats_path)
        tmp = key_path.with_suffix(".tmp")
        tmp.write_text(json.dumps({"key": key, "name": name,
                                   "files": sorted(str(Path(f).resolve()) for f in files)}, indent=2))
        tmp.replace(key_path)
    except OSError as e:
        log.warning("%s: cannot write the statistics cache (%s); continuing without it", cache_dir, e)
    return stats, False
