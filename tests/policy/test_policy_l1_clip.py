"""The l1 head's output clipping (issue 14, item 8): ours by default, OFT's (none) with ``clip_output: false``.

OFT's ``_unnormalize_actions`` (``prismatic/extern/hf/modeling_prismatic.py``) maps the raw head output
with ``0.5 (y + 1) (q99 - q01 + 1e-8) + q01`` where the mask is set and leaves other dims as they are.
"""

from __future__ import annotations

import numpy as np
import torch

from vla_lie_head.heads.l1 import L1HeadConfig, L1RegressionHead
from vla_lie_head.normalization import DimensionStatistics


def _head(clip: bool) -> L1RegressionHead:
    rng = np.random.default_rng(0)
    stats = DimensionStatistics.from_samples(rng.uniform(-0.5, 0.5, (100, 7)), mask=np.array([True] * 6 + [False]))
    torch.manual_seed(0)
    head = L1RegressionHead(L1HeadConfig(clip_output=clip), 7 * 4, stats)
    with torch.no_grad():
        head.model.fc2.weight.zero_()
        head.model.fc2.bias.copy_(torch.tensor([3.0, -3.0, 0.5, 2.0, -0.2, 1.5, 1.7]))
    return head


def test_default_clips_and_oft_mode_unnormalizes_the_raw_output():
    features = torch.randn(2, 8, 28)
    clipped, raw = _head(True).predict(features), _head(False).predict(features)
    assert clipped.abs().max() <= 1.0
    head = _head(False)
    y = head.model.fc2.bias.double()
    q01, q99 = head.q01.double(), head.q99.double()
    expect = torch.where(head.norm_mask, 0.5 * (y + 1) * (q99 - q01 + 1e-8) + q01, y)
    torch.testing.assert_close(raw[0, 0].double(), expect, rtol=1e-6, atol=1e-6)
    assert raw[..., 6].min() > 1.0  # the unmasked gripper dim passes through unclipped, as in OFT


def test_the_libero_long_l1_recipe_uses_ofts_unclipped_output():
    from pathlib import Path

    from vla_lie_head.training.config import build_train_config

    cfg = build_train_config(Path(__file__).resolve().parents[2] / "configs" / "libero_long_l1.yaml")
    assert cfg.policy.head.clip_output is False
