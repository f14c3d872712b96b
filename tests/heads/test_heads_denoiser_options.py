"""The score denoiser's ``conditioning: adaln`` (layers.AdaLNBlock, issue 20): what it computes, that it conditions
per token, that it trains through the head, and that ``add`` (the default, and every saved policy's) keeps its
parameter names. What it buys is measured by the study (results/study_adaln/), not here."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from tests.heads.conftest import F, head_cfg
from vla_lie_head.heads import build_head
from vla_lie_head.heads.layers import AdaLNBlock, ChunkDenoiser
from vla_lie_head.heads.score import ScoreHeadConfig


def test_unknown_conditioning_is_named_in_the_error():
    with pytest.raises(ValueError, match="conditioning.*'film'"):
        ScoreHeadConfig(name="lie", conditioning="film")
    with pytest.raises(ValueError, match="conditioning must be one of"):
        ChunkDenoiser(8, 4, 16, 1, 2, 4.0, 8, conditioning="film")


def test_block_is_the_modulated_pre_ln_block():
    torch.manual_seed(0)
    block = AdaLNBlock(16, 2, 2.0)
    nn.init.normal_(block.modulation.weight, std=0.5)
    x, c = torch.randn(3, 5, 16), torch.randn(3, 5, 16)
    sc1, sh1, g1, sc2, sh2, g2 = block.modulation(nn.functional.silu(c)).chunk(6, -1)
    ln = lambda v: nn.functional.layer_norm(v, (16,))  # noqa: E731
    h = ln(x) * (1 + sc1) + sh1
    y = x + (1 + g1) * block.attn(h, h, h, need_weights=False)[0]
    h = ln(y) * (1 + sc2) + sh2
    expected = y + (1 + g2) * block.mlp(h)
    torch.testing.assert_close(block(x, c), expected)


def test_zero_initialised_modulation_leaves_a_plain_block_and_conditioning_acts_per_token():
    torch.manual_seed(1)
    block = AdaLNBlock(16, 2, 2.0)
    x = torch.randn(2, 4, 16)
    # at initialisation the conditioning has no effect (scale, shift and gate start at 0)
    torch.testing.assert_close(block(x, torch.randn(2, 4, 16)), block(x, torch.zeros(2, 4, 16)))
    nn.init.normal_(block.modulation.weight, std=0.5)
    c = torch.zeros(2, 4, 16)
    c2 = c.clone()
    c2[0, 1] = 1.0  # change one token's conditioning
    diff = (block(x, c) - block(x, c2)).abs().sum(-1)
    assert diff[0, 1] > 1e-3 and diff[1].max() == 0  # another chunk is untouched


def test_adaln_score_head_has_its_own_blocks_and_trains(action_stats, batch):
    torch.manual_seed(0)
    add = build_head(head_cfg("lie"), F, action_stats)
    ada = build_head(head_cfg("lie", conditioning="adaln"), F, action_stats)
    keys = set(ada.state_dict())
    assert any(k.startswith("denoiser.blocks.0.modulation") for k in keys)
    assert not any(".mixer." in k for k in keys)
    assert any(".mixer." in k for k in add.state_dict())  # the default keeps the saved policies' names
    feats, actions = batch
    opt = torch.optim.Adam(ada.parameters(), lr=3e-3)
    first = None
    for step in range(30):
        torch.manual_seed(step % 3)
        loss, _ = ada.loss(feats, actions)
        first = float(loss.detach()) if first is None else first
        opt.zero_grad()
        loss.backward()
        opt.step()
    torch.manual_seed(0)
    assert float(ada.loss(feats, actions)[0].detach()) < first
    assert ada.predict(feats).shape == actions.shape
