"""The policy directory's layout and its atomic write (shared with the training checkpoints)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from vla_lie_head import policy_dir
from vla_lie_head.normalization import DatasetStatistics, DimensionStatistics
from vla_lie_head.utils.atomic import swap_in_directory, write_directory_atomically


def _stats() -> DatasetStatistics:
    rng = np.random.default_rng(0)
    return DatasetStatistics(action=DimensionStatistics.from_samples(rng.normal(size=(20, 7))),
                             proprio=DimensionStatistics.from_samples(rng.normal(size=(20, 8))),
                             num_transitions=20, num_trajectories=1, name="t")


def test_write_read_round_trip(tmp_path):
    state = {"adapter.w": torch.arange(6.0).reshape(2, 3), "head.b": torch.ones(4)}
    d = policy_dir.write_policy_dir(tmp_path / "p", {"head": {"name": "l1"}}, state, _stats(),
                                    metadata={"training_seed": 3})
    assert policy_dir.is_policy_dir(d) and sorted(p.name for p in d.iterdir()) == sorted(policy_dir.POLICY_FILES)
    files = policy_dir.read_policy_dir(d)
    assert files.meta["format_version"] == policy_dir.POLICY_FORMAT_VERSION
    assert policy_dir.training_seed(files.meta) == 3 and policy_dir.head_name(files.meta) == "l1"
    assert torch.equal(files.weights_with_prefix("adapter.")["w"], state["adapter.w"])
    assert files.stats.action.dim == 7


def test_checks_name_what_is_missing_or_wrong(tmp_path):
    with pytest.raises(FileNotFoundError, match="policy directory not found"):
        policy_dir.check_policy_dir(tmp_path / "nowhere")
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / policy_dir.CONFIG_FILE).write_text("{not json")
    with pytest.raises(FileNotFoundError, match=r"is missing \['model.safetensors', 'dataset_statistics.json'\]"):
        policy_dir.check_policy_dir(tmp_path / "d")
    for name in policy_dir.POLICY_FILES[1:]:
        (tmp_path / "d" / name).write_text("")
    with pytest.raises(ValueError, match="config.json: not valid JSON"):
        policy_dir.check_policy_dir(tmp_path / "d")
    (tmp_path / "d" / policy_dir.CONFIG_FILE).write_text(json.dumps({"format_version": 1}))
    with pytest.raises(KeyError, match="no 'policy' section"):
        policy_dir.check_policy_dir(tmp_path / "d")
    with pytest.raises(ValueError, match="tensor names must start with"):
        policy_dir.write_policy_dir(tmp_path / "e", {}, {"backbone.x": torch.ones(1)}, _stats())


def test_a_failed_write_leaves_the_old_directory_and_no_temporary(tmp_path):
    target = tmp_path / "p"
    write_directory_atomically(target, lambda tmp: (tmp / "a").write_text("old"))

    def fail(tmp):
        (tmp / "a").write_text("half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        write_directory_atomically(target, fail)
    assert (target / "a").read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["p"]
    write_directory_atomically(target, lambda tmp: (tmp / "b").write_text("new"))
    assert sorted(p.name for p in target.iterdir()) == ["b"] and sorted(p.name for p in tmp_path.iterdir()) == ["p"]


def test_swap_replaces_and_clears_a_stale_trash(tmp_path):
    final, tmp, trash = tmp_path / "final", tmp_path / "tmp", tmp_path / "trash"
    for d, text in ((final, "old"), (tmp, "new"), (trash, "stale")):
        d.mkdir()
        (d / "f").write_text(text)
    swap_in_directory(tmp, final, trash)
    assert (final / "f").read_text() == "new" and not tmp.exists() and not trash.exists()
