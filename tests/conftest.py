"""Test-wide settings: one intra-op thread per process.

The test models are tiny, so threads buy nothing, while several torch processes (accelerate's two
workers, simulator workers) on a 2-core machine each spawning a thread pool slow everything ~10x.
"""

import json
import os
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")
os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")
os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402
import torch  # noqa: E402

from tests.xdist_groups import group_of  # noqa: E402

torch.set_num_threads(1)


DURATIONS = Path(__file__).with_name("durations.json")  # seconds per group (scripts/ci/test_durations.py)


def _group(item) -> str:
    marker = item.get_closest_marker("xdist_group")
    if marker is not None:
        return marker.args[0] if marker.args else marker.kwargs.get("name", "")
    return group_of(item.nodeid.split("::")[0])


def pytest_collection_modifyitems(config, items) -> None:
    """Under pytest-xdist (the README's ``-n 2 --dist loadgroup``) a test file stays on one worker, so its
    module fixtures (a trained tiny policy, a demo file) are built once, as in a serial run; the Slurm tests
    share one node and one ``slurmctld``, so they all go to one worker. Without xdist the marks do nothing.

    The groups are then ordered longest first by ``tests/durations.json`` (a stable sort: a file's tests keep
    their order, unlisted groups follow in collection order), so the two workers end together instead of
    one running the heavy launch tests alone at the end (the training files are collected last)."""
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(_group(item)))
    seconds = json.loads(DURATIONS.read_text()) if DURATIONS.is_file() else {}
    items.sort(key=lambda item: -float(seconds.get(_group(item), 0.0)))
