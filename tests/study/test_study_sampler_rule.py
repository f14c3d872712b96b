"""The sampler rule: one sigma_max per task and geometry (whatever the seed), capped for SO(3)-noised geometries."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats as sps

from vla_lie_head.study.config import load_study_config
from vla_lie_head.study.model import StatePolicy
from vla_lie_head.study.runner import head_settings
from vla_lie_head.study.sampler_rule import SamplerRule


def test_the_group_cap_keeps_the_noise_map_one_to_one_for_99_percent_of_the_noise():
    cap = SamplerRule().group_cap
    assert cap == pytest.approx(0.9327, abs=1e-4)
    assert sps.chi(3).cdf(math.pi / cap) == pytest.approx(0.99)


@pytest.mark.parametrize("head", ["euclidean", "lie", "rotmat9"])
def test_the_rule_gives_one_setting_per_task_and_geometry_whatever_the_seed(head):
    cfg = load_study_config("configs/study.yaml")
    task = cfg.task_configs.build("keypose")
    settings = []
    for seed in (0, 1):
        rng = np.random.default_rng(seed)
        pool = task.draw_scenes(256, rng)
        actions = task.sample_truth(pool, 1, rng)[:, 0].astype(np.float32)
        policy = StatePolicy(task, head, pool.obs, actions, cfg.train.encoder, head_settings(cfg, "keypose"))
        settings.append(policy.sampler_settings)
        assert policy.head.schedule.sigma_max == pytest.approx(policy.sampler_settings["sigma_max"])
    assert settings[0] == settings[1] and settings[0]["prior"] == "marginal"
    if head == "lie":   # keypose's rotations sit near pi: 3 stds exceed the cap
        assert settings[0]["sigma_max"] == pytest.approx(SamplerRule().group_cap, abs=1e-6)
    if head == "euclidean":  # flat axis-angle across the cut: a large spread, no cap
        assert settings[0]["sigma_max"] > 3.0
