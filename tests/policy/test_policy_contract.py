"""The contract: one source of shapes; a head, policy, data or directory that disagrees is refused early,
naming where, the field and both values; policy directories written before the typed head still load."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from libero_eval import protocol
from vla_lie_head.backbone import BackboneConfig
from vla_lie_head.contract import ACTION_DIM, DEFAULT_SHAPES, PROPRIO_DIM, PolicyShapes, ShapeMismatch
from vla_lie_head.data import LiberoDataConfig
from vla_lie_head.data import schema
from vla_lie_head.heads import L1HeadConfig, ScoreHeadConfig, base, head_config_for_policy
from vla_lie_head.normalization import DatasetStatistics, DimensionStatistics
from vla_lie_head.policy import PolicyConfig, VLAPolicy
from vla_lie_head.policy_dir import CONFIG_FILE, STATS_FILE

from .test_policy import IMAGE, _obs, _policy, _stats


def test_every_default_shape_comes_from_the_contract():
    assert DEFAULT_SHAPES.num_slots == DEFAULT_SHAPES.chunk_size * DEFAULT_SHAPES.action_dim == 56
    assert BackboneConfig().num_action_slots == DEFAULT_SHAPES.num_slots
    assert BackboneConfig().num_images == DEFAULT_SHAPES.num_images == 2
    assert BackboneConfig().proprio_dim == PROPRIO_DIM == 8
    assert L1HeadConfig().chunk_size == ScoreHeadConfig().chunk_size == DEFAULT_SHAPES.chunk_size
    assert LiberoDataConfig().chunk_size == PolicyConfig().chunk_size == protocol.OPEN_LOOP_STEPS == 8
    assert base.ACTION_DIM is ACTION_DIM and protocol.ACTION_DIM is ACTION_DIM and schema.ACTION_DIM is ACTION_DIM
    assert schema.EE_DIM + schema.GRIPPER_DIM == PROPRIO_DIM
    assert PolicyConfig().shapes == DEFAULT_SHAPES


def test_shapes_reject_bad_numbers_and_name_both_values():
    with pytest.raises(ValueError, match="PolicyShapes.chunk_size"):
        PolicyShapes(chunk_size=0)
    with pytest.raises(ShapeMismatch, match=r"here: chunk_size is 4, expected 8"):
        DEFAULT_SHAPES.check("here", chunk_size=4)


def test_a_head_whose_chunk_size_disagrees_is_refused_at_construction():
    backbone = BackboneConfig(name="tiny", image_size=IMAGE, num_action_slots=28)
    with pytest.raises(ShapeMismatch, match=r"policy.head: chunk_size is 8, expected 4 \(policy.chunk_size\)"):
        PolicyConfig(backbone=backbone, chunk_size=4, head={"name": "l1", "chunk_size": 8})
    with pytest.raises(ShapeMismatch, match=r"chunk_size is 8, expected 4"):
        PolicyConfig(backbone=backbone, chunk_size=4, head=ScoreHeadConfig(name="lie"))
    # a mapping without chunk_size follows the policy
    cfg = PolicyConfig(backbone=backbone, chunk_size=4, head={"name": "lie", "width": 32})
    assert isinstance(cfg.head, ScoreHeadConfig) and cfg.head.chunk_size == 4 and cfg.head.width == 32
    policy = VLAPolicy(cfg, _stats())
    assert policy.head.chunk_size == policy.adapter.num_steps == 4
    assert policy.predict_action_chunk(_obs()).shape == (2, 4, 7)


def test_head_config_for_policy_refuses_what_is_not_a_head_config():
    with pytest.raises(TypeError, match="policy.head: expected a head config"):
        head_config_for_policy(["l1"], 8)
    typed = L1HeadConfig()
    assert head_config_for_policy(typed, 8) is typed


def test_backbone_slots_that_disagree_name_both_values():
    message = r"backbone.num_action_slots is 56, expected 28 \(chunk_size x action_dim = 4 x 7\)"
    with pytest.raises(ShapeMismatch, match=message):
        PolicyConfig(backbone=BackboneConfig(name="tiny"), chunk_size=4, head={"name": "l1"})


def test_data_chunk_length_that_disagrees_with_the_policy_is_refused():
    from vla_lie_head.training.config import TrainConfig

    with pytest.raises(ValueError, match=r"data.chunk_size is 4 but the policy needs 8"):
        TrainConfig(policy={"head": {"name": "l1"}}, data={"chunk_size": 4})


def test_statistics_of_other_dimensions_are_refused():
    rng = np.random.default_rng(0)
    stats = DatasetStatistics(action=DimensionStatistics.from_samples(rng.normal(size=(50, 7))),
                              proprio=DimensionStatistics.from_samples(rng.normal(size=(50, 9))),
                              num_transitions=50, num_trajectories=1, name="x")
    cfg = PolicyConfig(backbone=BackboneConfig(name="tiny", image_size=IMAGE), head={"name": "l1"})
    with pytest.raises(ShapeMismatch, match=r"proprio dim is 9, expected 8"):
        VLAPolicy(cfg, stats)


def _edit_config(directory, edit) -> None:
    path = directory / CONFIG_FILE
    meta = json.loads(path.read_text())
    edit(meta["policy"])
    path.write_text(json.dumps(meta))


def test_a_directory_whose_head_disagrees_names_the_file_and_both_values(tmp_path):
    d = _policy("l1").save_pretrained(tmp_path / "p")
    _edit_config(d, lambda p: p["head"].update(chunk_size=6))
    with pytest.raises(ShapeMismatch, match=rf"{d / CONFIG_FILE}: policy.head: chunk_size is 6, expected 8"):
        VLAPolicy.from_pretrained(d)


def test_a_directory_whose_statistics_disagree_names_the_statistics_file(tmp_path):
    d = _policy("l1").save_pretrained(tmp_path / "p")
    stats = _stats()
    rng = np.random.default_rng(1)
    DatasetStatistics(action=stats.action, proprio=DimensionStatistics.from_samples(rng.normal(size=(20, 9))),
                      num_transitions=20, num_trajectories=1, name="test").save(d / STATS_FILE)
    with pytest.raises(ShapeMismatch, match=rf"{d / STATS_FILE}: proprio.dim is 9, expected 8"):
        VLAPolicy.from_pretrained(d)


@pytest.mark.parametrize("head", ["l1", "lie"])
def test_a_directory_with_the_old_dict_head_still_loads_and_predicts_the_same(tmp_path, head):
    """Before the typed head, config.json held ``policy.head`` as the dict it was given (here the bare name)."""
    policy = _policy(head)
    d = policy.save_pretrained(tmp_path / "p")
    _edit_config(d, lambda p: p.update(head={"name": head}))
    if head == "lie":  # the saved weights have the default width; the old dict named only the head
        assert json.loads((d / CONFIG_FILE).read_text())["policy"]["head"] == {"name": "lie"}
    loaded = VLAPolicy.from_pretrained(d)
    assert type(loaded.config.head) is type(policy.config.head)
    assert loaded.config.head == policy.config.head
    obs = _obs()
    np.testing.assert_array_equal(loaded.predict_action_chunk(obs), policy.predict_action_chunk(obs))


def test_the_saved_head_config_is_the_full_typed_config(tmp_path):
    d = _policy("euclidean").save_pretrained(tmp_path / "p")
    head = json.loads((d / CONFIG_FILE).read_text())["policy"]["head"]
    assert head["name"] == "euclidean" and head["chunk_size"] == 8 and "width" in head
    torch.manual_seed(0)
    assert VLAPolicy.from_pretrained(d).config.head == ScoreHeadConfig(**head)


def test_a_data_config_for_a_policy_follows_its_shapes_and_crop():
    cfg = PolicyConfig(backbone=BackboneConfig(name="tiny", image_size=IMAGE, num_action_slots=28), chunk_size=4,
                       head={"name": "l1"}, crop_area=0.8)
    data = LiberoDataConfig.for_policy(cfg, data_dir="x", augment=False)
    assert (data.chunk_size, data.image_size, data.center_crop, data.augmentation.crop_area) == (4, IMAGE, True, 0.8)
    assert data.data_dir == "x" and not data.augment


def test_a_prebuilt_backbone_with_other_slots_is_refused():
    from vla_lie_head.backbone import build_backbone

    backbone = build_backbone(BackboneConfig(name="tiny", image_size=IMAGE, num_action_slots=28))
    cfg = PolicyConfig(backbone=BackboneConfig(name="tiny", image_size=IMAGE), head={"name": "l1"})
    with pytest.raises(ShapeMismatch, match=r"backbone: num_action_slots is 28, expected 56"):
        VLAPolicy(cfg, _stats(), backbone=backbone)
