"""Action heads: ``l1`` (OFT's MLP-ResNet) and the score-matching heads (one class, one geometry each)."""

from .base import ActionHead
from .gripper import GripperClassifier
from .l1 import L1HeadConfig, L1RegressionHead
from .layers import ChunkDenoiser, MLPResNet, MLPResNetBlock
from .registry import (
    HEAD_CONFIGS,
    HEADS,
    SCORE_HEADS,
    HeadConfig,
    build_head,
    head_config_for_policy,
    head_config_from_dict,
)
from .samplers import SAMPLERS, draw_noise, prior_draw, sample, sample_deterministic, sample_stochastic
from .schedules import SCHEDULES, VESchedule, VPSchedule, build_schedule, clean_from_noise, forward_noise, inference_times
from .score import ScoreHeadConfig, ScoreMatchingHead
from .targets import TARGETS, StateStatistics, default_state_statistics, state_statistics, state_to_target, target_to_state

__all__ = [
    "ActionHead", "GripperClassifier", "L1HeadConfig", "L1RegressionHead", "ChunkDenoiser", "MLPResNet",
    "MLPResNetBlock", "HEAD_CONFIGS", "HEADS", "HeadConfig", "build_head", "head_config_for_policy",
    "head_config_from_dict", "SAMPLERS",
    "draw_noise", "sample", "sample_deterministic", "sample_stochastic", "SCHEDULES", "VESchedule", "VPSchedule",
    "build_schedule", "clean_from_noise", "forward_noise", "inference_times", "ScoreHeadConfig",
    "ScoreMatchingHead", "SCORE_HEADS", "prior_draw", "TARGETS", "StateStatistics", "default_state_statistics",
    "state_statistics", "state_to_target", "target_to_state",
]
