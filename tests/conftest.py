"""Test-wide settings: one intra-op thread per process.

The test models are tiny, so threads buy nothing, while several torch processes (accelerate's two
workers, simulator workers) on a 2-core machine each spawning a thread pool slow everything ~10x.
"""

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")
os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")
os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(1)


def pytest_collection_modifyitems(config, items) -> None:
    """Under pytest-xdist (the README's ``-n 2 --dist loadgroup``) a test file stays on one worker, so its
    module fixtures (a trained tiny policy, a demo file) are built once, as in a serial run; the Slurm tests
    share one node and one ``slurmctld``, so they all go to one worker. Without xdist the marks do nothing."""
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            path = item.nodeid.split("::")[0]
            item.add_marker(pytest.mark.xdist_group("slurm" if path.startswith("tests/cluster/") else path))
