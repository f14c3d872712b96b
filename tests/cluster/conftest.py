"""The cluster tests run against a real Slurm: the one-node cluster of scripts/ci/slurm_up.sh (CI starts it).

Without Slurm (no ``sinfo``, or no node up) or without submitit, they skip and say why. The jobs import
this checkout (``PYTHONPATH``), as they would import the installed package on a cluster.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def _slurm_missing() -> str | None:
    try:
        import submitit  # noqa: F401
    except ImportError:
        return "submitit is not installed (pip install -e '.[cluster]')"
    if shutil.which("sinfo") is None or shutil.which("sbatch") is None:
        return "no Slurm here (apt-get install slurm-wlm munge, then scripts/ci/slurm_up.sh)"
    proc = subprocess.run(["sinfo", "-h", "-o", "%T"], capture_output=True, text=True, timeout=30)
    states = proc.stdout.split()
    if proc.returncode != 0 or not any(s in ("idle", "mixed", "allocated") for s in states):
        return f"Slurm is not up (sinfo: {(proc.stderr or proc.stdout).strip() or 'no node'}); start it: scripts/ci/slurm_up.sh"
    return None


@pytest.fixture
def slurm(monkeypatch):
    """Skip without a running Slurm; jobs submitted from the test import this checkout."""
    reason = _slurm_missing()
    if reason:
        pytest.skip(reason)
    monkeypatch.setenv("PYTHONPATH", str(REPO))
    monkeypatch.setenv("OMP_NUM_THREADS", "1")


def queue_ids() -> list[str]:
    out = subprocess.run(["squeue", "-h", "-r", "-o", "%i"], capture_output=True, text=True, timeout=30).stdout
    return out.split()


@pytest.fixture(scope="session")
def demo_dir(tmp_path_factory) -> Path:
    """The real demo dataset, once per session (as tests/training's fixture)."""
    from vla_lie_head.data import ensure_demo_dataset

    root = tmp_path_factory.mktemp("demo") / "demo"
    ensure_demo_dataset(root)
    return root
