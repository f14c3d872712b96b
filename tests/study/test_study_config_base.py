"""Study configs that start from another (``base:``), and the second instrument's config saying only what differs."""

from __future__ import annotations

import pytest

from vla_lie_head.study.config import load_study_config
from vla_lie_head.utils.config import to_dict


def test_a_child_config_merges_mappings_and_replaces_the_rest(tmp_path):
    (tmp_path / "base.yaml").write_text(
        "seeds: [0, 1, 2]\nruns_dir: runs/a\nhead_settings:\n  score: {width: 64, num_layers: 2}\n"
        "ablation: {tasks: [keypose], heads: [lie], seeds: [0]}\n")
    (tmp_path / "child.yaml").write_text(
        "base: base.yaml\nseeds: [3, 4]\nhead_settings:\n  score: {width: 32}\nablation: null\n")
    cfg = load_study_config(tmp_path / "child.yaml", overrides=["parallel_jobs=1"])
    assert cfg.seeds == [3, 4] and cfg.runs_dir == "runs/a" and cfg.parallel_jobs == 1
    assert cfg.head_settings["score"] == {"width": 32, "num_layers": 2}
    assert cfg.ablation is None


def test_a_missing_or_looping_base_is_named(tmp_path):
    (tmp_path / "a.yaml").write_text("base: nowhere.yaml\n")
    with pytest.raises(FileNotFoundError, match="a.yaml: 'base' names .*nowhere.yaml"):
        load_study_config(tmp_path / "a.yaml")
    (tmp_path / "b.yaml").write_text("base: c.yaml\n")
    (tmp_path / "c.yaml").write_text("base: b.yaml\n")
    with pytest.raises(ValueError, match="'base' chain loops back"):
        load_study_config(tmp_path / "b.yaml")
    (tmp_path / "d.yaml").write_text("base: [x]\n")
    with pytest.raises(ValueError, match="'base' must be a path"):
        load_study_config(tmp_path / "d.yaml")


def test_the_adaln_study_differs_from_the_fair_study_only_where_it_says():
    fair = to_dict(load_study_config("configs/study.yaml"))
    adaln = to_dict(load_study_config("configs/study_adaln.yaml"))
    differing = sorted(k for k in fair if fair[k] != adaln[k])
    assert differing == ["ablation", "docs_path", "head_settings", "output_dir", "report_notes", "runs_dir"]
    score_f, score_a = fair["head_settings"]["score"], adaln["head_settings"]["score"]
    assert {k for k in score_a if score_a.get(k) != score_f.get(k)} == {"conditioning", "denoiser_input"}
    assert (score_a["conditioning"], score_a["denoiser_input"]) == ("adaln", "executed_embedding")
    assert fair["head_settings"]["l1"] == adaln["head_settings"]["l1"]
