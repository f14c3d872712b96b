"""A task's kept scripted demos as one file in LIBERO's raw layout (``<task name>_demo.hdf5``).

``data`` carries the released attributes (``problem_info``, the BDDL file, ``env_args``) and
``scripted_record``: the recording's identity as JSON (suite, task, record seed, step limit, expert code,
demos wanted, attempt cap), by which a rerun of the same command recognises a finished file. Each
``demo_<i>`` (i = 0, 1, ... in attempt order) carries ``scripted_attempt``, ``scripted_seed`` (its
``env.seed``) and ``scripted_choices`` (JSON: ``order``, the objects in pick order; ``yaw_deg``, each
grasp's turn from the canonical grasp). The file appears complete or not at all (written beside, renamed).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import h5py

from ..suites import TaskInfo
from .rollout import Attempt


def demo_path(out_dir: str | Path, task: TaskInfo) -> Path:
    return Path(out_dir) / f"{task.name}_demo.hdf5"


def read_record(path: Path) -> dict[str, Any] | None:
    """The ``scripted_record`` of an existing demo file (None: the file has none, e.g. not the recorder's)."""
    with h5py.File(path, "r", locking=False) as f:
        raw = f["data"].attrs.get("scripted_record") if "data" in f else None
    return json.loads(raw) if raw is not None else None


def write_demo_file(path: Path, task: TaskInfo, kept: list[Attempt], record: dict[str, Any]) -> None:
    from vla_lie_head.data.writer import write_demo, write_released_attrs

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    bddl = Path(task.bddl_file)
    with h5py.File(tmp, "w") as f:
        data = f.create_group("data")
        for i, attempt in enumerate(kept):
            attempt.arrays.attrs.update(scripted_attempt=attempt.index, scripted_seed=attempt.seed,
                                        scripted_choices=json.dumps(attempt.choices, sort_keys=True))
            write_demo(data, f"demo_{i}", attempt.arrays, "raw")
        write_released_attrs(data, env_name="libero", problem_name=task.name, instruction=task.language,
                             bddl_file_name=str(bddl), bddl_file_content=bddl.read_text(), env_kwargs={},
                             num_demos=len(kept), total=int(sum(len(a.arrays) for a in kept)))
        data.attrs["scripted_record"] = json.dumps(record, sort_keys=True)
    tmp.replace(path)
