"""Several demo files of one task -> one file: the aggregated dataset DAgger trains on.

DAgger (``libero_eval/scripted/takeover.py``) aggregates: the policy trains on the expert's demos *and* the
expert-labelled states of the learner's rollouts. Both arrive as regenerated files of the same task; the
trainer and the closed-loop experiment read one ``<task>_demo.hdf5`` per task, so they are merged into one.

Every demo group is copied whole (datasets, ``obs``, attributes) under a fresh key ``demo_0 .. demo_N-1``
in source order, with a ``merged_from`` attribute (``<file name>:<key>``) naming where it came from. The
demos must agree on which datasets they hold (a demo without ``expert_actions`` beside one with it would
train on two kinds of label): a mismatch is refused, naming the file, the key and the datasets. The output
is written under a temporary name and renamed into place; an existing output is never overwritten.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import h5py

from .schema import demo_keys


def _datasets(group: h5py.Group) -> list[str]:
    names: list[str] = []
    group.visititems(lambda name, obj: names.append(name) if isinstance(obj, h5py.Dataset) else None)
    return sorted(names)


def merge_demo_files(sources: list[str | Path], dst: str | Path) -> dict[str, Any]:
    """Copy every demo of ``sources`` (in order) into a new file ``dst``; returns a report."""
    sources, dst = [Path(s) for s in sources], Path(dst)
    if len(sources) < 2:
        raise ValueError(f"merge_demo_files: expected two or more source files, got {[str(s) for s in sources]}")
    if dst.exists():
        raise FileExistsError(f"{dst}: exists; not overwriting (remove it or choose another output)")
    names = {s.name for s in sources}
    if len(names) != 1:
        raise ValueError(f"merge_demo_files: the sources are files of different tasks ({sorted(names)}); "
                         "a merged file holds one task's demos")
    reference: tuple[str, str, list[str]] | None = None
    report: dict[str, Any] = {"output": str(dst), "sources": [], "demos": 0}
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_name(dst.name + ".tmp")
    try:
        with h5py.File(tmp, "w") as fout:
            out = fout.create_group("data")
            for src in sources:
                if not src.is_file():
                    raise FileNotFoundError(f"{src}: no such demo file")
                with h5py.File(src, "r", locking=False) as fin:
                    if "data" not in fin:
                        raise ValueError(f"{src}: missing top-level group 'data'; not a LIBERO demonstration file")
                    keys = demo_keys(src, fin["data"])
                    if not keys:
                        raise ValueError(f"{src}: data holds no demo_<i> groups")
                    for key in keys:
                        held = _datasets(fin["data"][key])
                        if reference is None:
                            reference = (str(src), key, held)
                        elif held != reference[2]:
                            raise ValueError(
                                f"{src}: data/{key} holds datasets {held}, but {reference[0]}: data/{reference[1]} "
                                f"holds {reference[2]}; demos with different datasets are not merged")
                        new = f"demo_{report['demos']}"
                        fin.copy(fin["data"][key], out, name=new)
                        out[new].attrs["merged_from"] = f"{src.name}:{key}"
                        report["demos"] += 1
                    report["sources"].append({"file": str(src), "demos": len(keys)})
        tmp.replace(dst)
    finally:
        tmp.unlink(missing_ok=True)
    return report
