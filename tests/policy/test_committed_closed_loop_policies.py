"""The condition-(a) policies committed under results/libero_closed_loop*/policies (the README's one-liners
evaluate them): each still loads through the harness's loader and answers a privileged-state batch."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

ROOT = Path(__file__).resolve().parents[2]
COMMITTED = sorted((ROOT / "results").glob("libero_closed_loop*/policies/*/config.json"))


@pytest.mark.parametrize("config", COMMITTED, ids=[p.parent.name for p in COMMITTED])
def test_a_committed_closed_loop_policy_loads_and_answers(config):
    from libero_eval.policies import load_policy

    policy = load_policy(str(config.parent)).policy
    assert policy.needs_privileged_state and not policy.needs_images
    rows = torch.zeros(2, policy.config.proprio_dim)
    chunks = policy.predict_chunk(None, rows, ["put both the alphabet soup and the tomato sauce in the basket"] * 2,
                                  seeds=[0, 1]).numpy()
    assert chunks.shape == (2, 8, 7) and np.isfinite(chunks).all()


def test_the_readme_names_a_committed_policy():
    readme = (ROOT / "README.md").read_text()
    assert COMMITTED and any(p.parent.relative_to(ROOT).as_posix() in readme for p in COMMITTED)
