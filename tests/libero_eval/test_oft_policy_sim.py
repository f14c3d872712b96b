"""``eval_libero.py --policy oft:<dir>`` end to end in the real simulator (a tiny OFT-layout checkpoint)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("libero.libero")

from libero_eval.results import read_records  # noqa: E402
from tests.libero_eval.test_oft_policy import write_tiny_oft_checkpoint  # noqa: E402

pytestmark = pytest.mark.sim
ROOT = Path(__file__).resolve().parents[2]


def test_cli_runs_an_oft_checkpoint_episode(tmp_path):
    pytest.importorskip("simplejpeg")  # OFT's JPEG decode (the libero extra)
    ckpt = write_tiny_oft_checkpoint(tmp_path / "openvla-7b-oft-tiny")
    out = tmp_path / "run"
    cmd = [sys.executable, str(ROOT / "scripts" / "eval_libero.py"), "--policy", f"oft:{ckpt}",
           "--gripper-convention", "oft", "--suite", "libero_10", "--tasks", "0", "--trials-per-task", "1",
           "--max-steps", "16", "--workers", "1", "--out", str(out), "--no-progress"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=500)
    assert done.returncode == 0, done.stderr[-2000:]
    (record,) = read_records(out / "episodes.jsonl")
    assert record["policy_id"] == "openvla-7b-oft-tiny" and record["group"] == "oft-l1"
    assert record["error"] is None and record["steps"] == 16
