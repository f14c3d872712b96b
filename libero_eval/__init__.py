"""LIBERO evaluation: OpenVLA-OFT's protocol, a parallel/sharded/resumable runner, and reports.

Import-light on purpose: the simulator is imported only inside the functions that need it, after
:func:`libero_eval.headless.prepare_process` has chosen a headless OpenGL backend; and the names below are
imported on first use, so that ``vla-eval --help`` does not wait for torch. The job runner is
``libero_eval.evaluate.evaluate`` (``libero_eval.evaluate`` is its module: a lazily exported function of
the same name would be shadowed by the module as soon as anything imports it).
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "EvalJobConfig": "config", "PolicyEntry": "config", "load_job_config": "config",
    "parse_shard": "evaluate", "BASELINES": "policies", "load_policy": "policies",
    "EpisodeWriter": "results", "merge_files": "results", "read_records": "results", "SUITE_MAX_STEPS": "suites",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'libero_eval' has no attribute {name!r}")
    return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
