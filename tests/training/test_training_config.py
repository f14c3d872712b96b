"""The training config: defaults per head, overrides, and clear errors for contradictions and typos."""

from __future__ import annotations

from pathlib import Path

import pytest

from vla_lie_head.training.config import build_train_config, config_from_yaml_text, config_to_yaml
from vla_lie_head.training.optim import lr_factor
from vla_lie_head.utils.config import to_dict

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
ROOT_CONFIGS = [str(CONFIGS / f"libero_long_{h}.yaml") for h in ("l1", "euclidean", "lie")]


@pytest.mark.parametrize("head", ["l1", "euclidean", "lie"])
def test_default_config_per_head(head):
    cfg = build_train_config(head=head)
    assert cfg.head_name == head
    assert cfg.policy.backbone.name == "tiny"
    assert cfg.data.image_size == cfg.policy.image_size  # the data follows the policy
    assert cfg.data.chunk_size == cfg.policy.chunk_size
    assert cfg.run_dir.name == f"{head}-seed{cfg.seed}"
    if head != "l1":
        assert cfg.policy.head.width == 128  # the YAML's heads.<name> section applied
    # the resolved config round-trips through the YAML saved in the run directory
    assert to_dict(config_from_yaml_text(config_to_yaml(cfg))) == to_dict(cfg)


def test_overrides_and_seed():
    cfg = build_train_config(head="lie", overrides=["optim.lr=1e-4", "run.run_name=x", "policy.head.width=64"],
                             seed=3)
    assert cfg.optim.lr == 1e-4 and cfg.seed == 3 and cfg.data.seed == 3
    assert cfg.policy.head.width == 64
    assert str(cfg.run_dir).endswith("x")


def test_switching_head_drops_the_other_heads_fields(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("policy:\n  head: {name: lie, width: 64}\n")
    assert build_train_config(path).policy.head.width == 64
    assert not hasattr(build_train_config(path, head="l1").policy.head, "width")


@pytest.mark.parametrize(
    "override, match",
    [
        ("optim.lrr=1", "unknown field"),
        ("optim.mixed_precision=fp8", "mixed_precision"),
        ("data.image_size=64", "follows the policy"),
        ("policy.head.name=l1", "--head"),
        ("heads.mlp={}", "unknown head"),
    ],
)
def test_bad_overrides_are_clear_errors(override, match):
    with pytest.raises((KeyError, ValueError), match=match):
        build_train_config(head="lie", overrides=[override])


@pytest.mark.parametrize("path", ROOT_CONFIGS)
def test_libero_long_recipes_follow_oft(path):
    cfg = build_train_config(path)
    assert path.endswith(f"libero_long_{cfg.head_name}.yaml")
    b, o = cfg.policy.backbone, cfg.optim
    assert (b.name, b.num_images, b.lora_rank, b.lora_alpha, b.lora_dropout) == ("openvla-7b", 2, 32, 16, 0.0)
    assert (o.batch_size, o.lr, o.num_steps_before_decay, o.max_steps, o.mixed_precision) == (
        8, 5e-4, 100_000, 150_000, "bf16")
    assert o.weight_decay == 0.01  # OFT builds AdamW(params, lr): torch's default weight decay
    assert cfg.run.save_every == 10_000 and cfg.data.augment


def test_lr_schedule_warmup_and_step_decay():
    cfg = build_train_config(head="l1", overrides=["optim.warmup_steps=4", "optim.num_steps_before_decay=10"]).optim
    assert [lr_factor(s, cfg) for s in (0, 3, 9, 10, 50)] == [0.25, 1.0, 1.0, 0.1, 0.1]


def test_per_head_overrides_tune_the_chosen_head_and_policy_head_wins():
    cfg = build_train_config(head="lie", overrides=["heads.lie.lambda_pos=10", "heads.euclidean.lambda_pos=3"])
    assert cfg.policy.head.lambda_pos == 10
    cfg = build_train_config(head="lie", overrides=["heads.lie.lambda_pos=10", "policy.head.lambda_pos=2"])
    assert cfg.policy.head.lambda_pos == 2
