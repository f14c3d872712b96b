"""Merging one task's demo files (DAgger's aggregated dataset): every demo copied whole, renumbered, traced."""

import h5py
import numpy as np
import pytest

from vla_lie_head.data.merge import merge_demo_files
from vla_lie_head.data.schema import scan_files

from .conftest import FILENAME, make_demo, write_file


def _files(tmp_path, counts, labels=(True, True)):
    paths = []
    for j, (n, with_labels) in enumerate(zip(counts, labels)):
        (tmp_path / f"src{j}").mkdir()
        demos = []
        for i in range(n):
            d, _ = make_demo(T=6 + i, seed=10 * j + i)
            if with_labels:
                d.expert_actions = d.actions * 0.5
            demos.append(d)
        paths.append(write_file(tmp_path / f"src{j}" / FILENAME, demos, "regenerated"))
    return paths


def test_every_demo_is_copied_whole_renumbered_and_names_its_origin(tmp_path):
    a, b = _files(tmp_path, (2, 3))
    out = tmp_path / "merged" / FILENAME
    report = merge_demo_files([a, b], out)
    assert report["demos"] == 5 and [s["demos"] for s in report["sources"]] == [2, 3]
    with h5py.File(out, "r") as f, h5py.File(a, "r") as fa, h5py.File(b, "r") as fb:
        assert sorted(f["data"].keys(), key=lambda k: int(k[5:])) == [f"demo_{i}" for i in range(5)]
        origin = [(fa, "demo_0"), (fa, "demo_1"), (fb, "demo_0"), (fb, "demo_1"), (fb, "demo_2")]
        for i, (src, key) in enumerate(origin):
            got = f["data"][f"demo_{i}"]
            assert got.attrs["merged_from"] == f"{FILENAME}:{key}"
            for name in ("actions", "expert_actions", "obs/ee_states", "obs/agentview_rgb", "states"):
                np.testing.assert_array_equal(got[name][()], src["data"][key][name][()])
    records = scan_files([out], action_key="expert_actions")  # the trainer's reader takes it as it is
    assert len(records) == 5


def test_demos_with_other_datasets_are_refused_by_file_and_key(tmp_path):
    a, b = _files(tmp_path, (1, 2), labels=(True, False))
    out = tmp_path / "merged" / FILENAME
    with pytest.raises(ValueError, match=r"src1/.*data/demo_0 holds datasets .*src0/.*data/demo_0 holds"):
        merge_demo_files([a, b], out)
    assert not out.exists() and not out.with_name(out.name + ".tmp").exists()  # nothing half-written is left


def test_an_existing_output_one_source_or_two_tasks_are_refused(tmp_path):
    a, b = _files(tmp_path, (1, 1))
    out = tmp_path / FILENAME
    out.write_bytes(b"finished work")
    with pytest.raises(FileExistsError, match="not overwriting"):
        merge_demo_files([a, b], out)
    assert out.read_bytes() == b"finished work"
    with pytest.raises(ValueError, match="two or more"):
        merge_demo_files([a], tmp_path / "x" / FILENAME)
    other = b.with_name("OTHER_task_demo.hdf5")
    b.rename(other)
    with pytest.raises(ValueError, match="different tasks"):
        merge_demo_files([a, other], tmp_path / "y" / FILENAME)
