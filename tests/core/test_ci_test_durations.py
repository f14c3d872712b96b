"""scripts/ci/test_durations.py: pytest's --durations lines -> seconds per xdist group, longest first."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
LOG = """\
============================= slowest durations ==============================
12.50s call     tests/training/test_a.py::test_one
 0.50s setup    tests/training/test_a.py::test_one
 3.00s call     tests/cluster/test_cluster_eval.py::test_x[p0]
 4.00s teardown tests/cluster/test_cluster_study.py::test_y
 7.25s call     tests/libero_eval/test_b.py::test_two
1060 passed, 4 skipped in 863.32s (0:14:23)
"""


def test_durations_sum_per_group_with_the_slurm_tests_as_one_and_sort_longest_first(tmp_path):
    log = tmp_path / "pytest.log"
    log.write_text(LOG)
    out = subprocess.run([sys.executable, str(ROOT / "scripts/ci/test_durations.py"), str(log)],
                         capture_output=True, text=True, check=True).stdout
    got = json.loads(out)
    assert got == {"tests/training/test_a.py": 13.0, "tests/libero_eval/test_b.py": 7.2, "slurm": 7.0}
    assert list(got) == ["tests/training/test_a.py", "tests/libero_eval/test_b.py", "slurm"]


def test_the_committed_durations_name_files_that_exist():
    listed = json.loads((ROOT / "tests/durations.json").read_text())
    missing = [g for g in listed if g != "slurm" and not (ROOT / g).is_file()]
    assert not missing, f"tests/durations.json lists test files that are gone: {missing} (refresh it, see README)"
