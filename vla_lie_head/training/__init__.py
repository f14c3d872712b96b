"""The training loop behind ``scripts/finetune.py`` (accelerate: CPU, one GPU, many GPUs or nodes)."""

from .checkpoint import TrainingProgress, latest_checkpoint, list_checkpoints, resolve_resume, save_checkpoint
from .config import (
    LoaderConfig,
    OptimConfig,
    RunConfig,
    TrainConfig,
    build_train_config,
    config_from_yaml_text,
    config_to_yaml,
)
from .metrics_log import METRICS_FILE, read_metrics
from .trainer import POLICY_DIR, TrainingStopped, TrainResult, make_accelerator, summarize, train
from .validation import action_errors, evaluate

__all__ = [
    "TrainingProgress", "latest_checkpoint", "list_checkpoints", "resolve_resume", "save_checkpoint",
    "LoaderConfig", "OptimConfig", "RunConfig", "TrainConfig", "build_train_config", "config_from_yaml_text",
    "config_to_yaml", "METRICS_FILE", "read_metrics", "POLICY_DIR", "TrainingStopped", "TrainResult", "make_accelerator",
    "summarize", "train", "action_errors", "evaluate",
]
