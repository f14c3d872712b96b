"""A VLA policy: backbone + adapter + head, its config (the policy's shapes) and its one prediction path.

The backbone runs once per chunk; the head (regression or a K-step sampler) works on the cached
features. The processor (``vla_lie_head.processor``) turns frames into model images and normalizes the
proprio; the normalization statistics travel with the policy so that one directory (``policy_dir``) is
enough to act. Every prediction -- the harness's ``predict_action_chunk``, training's validation and the
experiment's measurements -- goes through :meth:`VLAPolicy.predict_chunk`.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np
import torch
from torch import nn

from vla_lie_head.adapter import ActionSlotAdapter
from vla_lie_head.backbone import BackboneConfig, apply_lora, build_backbone, load_backbone, save_backbone
from vla_lie_head.contract import DEFAULT_SHAPES, PolicyShapes, ShapeMismatch, check_equal
from vla_lie_head.heads import build_head, head_config_for_policy
from vla_lie_head.normalization import DatasetStatistics
from vla_lie_head.oft_format import migrate_legacy_l1_names, save_oft_components
from vla_lie_head.policy_dir import (  # noqa: F401  (re-exported: the layout's names, kept for callers)
    CONFIG_FILE,
    POLICY_FORMAT_VERSION,
    STATS_FILE,
    WEIGHTS_FILE,
    read_policy_dir,
    write_policy_dir,
)
from vla_lie_head.processor import PolicyProcessor
from vla_lie_head.utils.config import from_dict, to_dict


@dataclass
class PolicyConfig:
    """Everything needed to rebuild a policy; its :attr:`shapes` are the single source of every shape.

    ``head`` is a typed head config (``heads.HeadConfig``) after construction; a mapping (YAML, an old
    ``config.json``) is typed by the registry, and its ``chunk_size`` follows the policy's.
    """

    backbone: BackboneConfig = field(default_factory=BackboneConfig)
    head: Any = field(default_factory=lambda: {"name": "lie"})  # HeadConfig (a mapping is accepted)
    chunk_size: int = DEFAULT_SHAPES.chunk_size
    action_dim: int = DEFAULT_SHAPES.action_dim
    center_crop: bool = True  # eval-time center crop with the area of training's random crop
    crop_area: float = 0.9
    adapter_proj_dim: int | None = None

    def __post_init__(self) -> None:
        if isinstance(self.backbone, dict):
            self.backbone = from_dict(BackboneConfig, self.backbone, "policy.backbone")
        self.head = head_config_for_policy(self.head, self.chunk_size, "policy.head")
        shapes = self.shapes  # validates the numbers
        check_equal("policy", "backbone.num_action_slots", self.backbone.num_action_slots, shapes.num_slots,
                    f"chunk_size x action_dim = {self.chunk_size} x {self.action_dim}")
        if not 0.0 < self.crop_area <= 1.0:
            raise ValueError(f"policy.crop_area must be in (0, 1], got {self.crop_area}")

    @property
    def shapes(self) -> PolicyShapes:
        return PolicyShapes(chunk_size=self.chunk_size, action_dim=self.action_dim, num_images=self.num_images,
                            image_size=self.image_size, proprio_dim=self.proprio_dim)

    @property
    def head_name(self) -> str:
        return str(self.head.name)

    @property
    def image_size(self) -> int:
        return int(self.backbone.image_size)

    @property
    def num_images(self) -> int:
        return int(self.backbone.num_images)

    @property
    def proprio_dim(self) -> int:
        return int(self.backbone.proprio_dim)

    def processor(self) -> PolicyProcessor:
        """The model side of the processor for this config (evaluation crop, no augmentation)."""
        return PolicyProcessor(image_size=self.image_size, crop_area=self.crop_area if self.center_crop else 1.0,
                               objects=tuple(self.backbone.state_objects))


def _check_instructions(instructions: Any) -> int:
    if isinstance(instructions, str) or not isinstance(instructions, Sequence):
        raise TypeError(f"batch['instruction']: expected a list of B strings, got {type(instructions).__name__}")
    if len(instructions) == 0 or any((not isinstance(s, str)) or not s.strip() for s in instructions):
        raise ValueError("batch['instruction']: every sample needs a non-empty instruction string")
    return len(instructions)


class VLAPolicy(nn.Module):
    """Backbone -> adapter -> head. See ``docs/walkthrough.md`` for the path of one observation."""

    def __init__(self, config: PolicyConfig, stats: DatasetStatistics, backbone: nn.Module | None = None):
        """``backbone`` may be passed in already built (e.g. loaded from a directory) to avoid building twice."""
        super().__init__()
        shapes = config.shapes
        check_equal("policy statistics", "action dim", stats.action.dim, shapes.action_dim, "policy.action_dim")
        check_equal("policy statistics", "proprio dim", stats.proprio.dim, shapes.proprio_dim,
                    "policy.backbone.proprio_dim")
        self.config = config
        self.stats = stats
        self.processor = self.make_processor(config)
        if backbone is None:
            backbone = build_backbone(config.backbone)
            if config.backbone.use_lora:
                backbone = apply_lora(backbone, config.backbone)
        check_equal("backbone", "num_action_slots", backbone.config.num_action_slots, shapes.num_slots,
                    "the policy's chunk_size x action_dim")
        self.backbone = backbone
        self.adapter = ActionSlotAdapter(num_steps=shapes.chunk_size, slots_per_step=shapes.action_dim,
                                         hidden_size=self.backbone.hidden_size, proj_dim=config.adapter_proj_dim)
        self.head = build_head(config.head, self.adapter.feature_dim, stats.action)
        check_equal(f"{config.head_name} head", "chunk_size", self.head.chunk_size, shapes.chunk_size,
                    "policy.chunk_size")

    def make_processor(self, config: PolicyConfig) -> PolicyProcessor:
        """The processor this policy's inputs go through; a policy with another pipeline overrides it."""
        return config.processor()

    @property
    def device(self) -> torch.device:
        return next(self.head.parameters()).device

    @property
    def uses_images(self) -> bool:
        """False for the privileged-state condition (``backbone/state_encoder.py``): no frame is read."""
        return bool(getattr(self.backbone, "uses_images", True))

    @property
    def needs_privileged_state(self) -> bool:
        """The harness's seam (``libero_eval.runner``): attach the simulator's object poses to each request."""
        return bool(self.config.backbone.state_objects)

    @property
    def needs_images(self) -> bool:
        """The harness's seam: without images it renders no camera after the reset."""
        return self.uses_images

    @property
    def gripper_convention(self) -> str:
        return self.processor.gripper_convention

    def _check_inputs(self, images: Any, proprio: Any, instructions: Any, channels_last: bool) -> int:
        """Shapes of one batch of inputs, raw frames (``channels_last``) or model images; returns B."""
        b = _check_instructions(instructions)
        s = self.config.shapes
        if tuple(proprio.shape) != (b, s.proprio_dim):
            raise ValueError(f"batch['proprio']: expected shape (B={b}, {s.proprio_dim}), got {tuple(proprio.shape)}")
        if not self.uses_images:  # the privileged-state condition: frames, if any, are not read
            return b
        if images is None:
            raise KeyError("batch: missing 'images'")
        if images.dtype not in (torch.uint8, np.uint8):
            raise TypeError(f"batch['images']: expected dtype uint8, got {images.dtype}")
        lead_ok = images.ndim == 5 and tuple(images.shape[:2]) == (b, s.num_images)
        if channels_last:
            ok, want = lead_ok and images.shape[4] == 3, f"(B={b}, N={s.num_images}, H, W, 3)"
        else:
            ok = lead_ok and tuple(images.shape[2:]) == (3, s.image_size, s.image_size)
            want = f"(B={b}, N={s.num_images}, 3, {s.image_size}, {s.image_size})"
        if not ok:
            raise ValueError(f"batch['images']: expected shape {want}, got {tuple(images.shape)}")
        return b

    def _check_batch(self, batch: dict[str, Any], channels_last: bool, proprio: Any = None) -> int:
        for key in ("images", "proprio", "instruction") if self.uses_images else ("proprio", "instruction"):
            if key not in batch:
                raise KeyError(f"batch: missing {key!r}; a batch needs 'images', 'proprio' and 'instruction'")
        proprio = batch["proprio"] if proprio is None else proprio
        return self._check_inputs(batch.get("images"), proprio, batch["instruction"], channels_last)

    def encode(self, images: torch.Tensor | None, proprio: torch.Tensor, instructions: list[str]) -> torch.Tensor:
        """One backbone call -> head features ``(B, H, F)``; ``images`` uint8 (B, N, 3, S, S) (None: a backbone
        that reads none)."""
        proprio_n = self.processor.normalize_proprio(proprio, self.stats.proprio).to(proprio.device)
        slot_hidden = self.backbone(images, proprio_n, list(instructions))
        return self.adapter(slot_hidden.float())

    # ------------------------------------------------------------------ training
    def forward(self, batch: dict[str, Any]) -> tuple[torch.Tensor, dict[str, float]]:
        """Training loss on a batch of the training format (model images, raw actions)."""
        b = self._check_batch(batch, channels_last=False)
        if "actions" not in batch:
            raise KeyError("batch: missing 'actions' (B, chunk, 7) for the training loss")
        actions = batch["actions"]
        want = (b, *self.config.shapes.chunk_shape)
        if tuple(actions.shape) != want:
            raise ValueError(f"batch['actions']: expected shape {want}, got {tuple(actions.shape)}")
        dev = self.device
        images = batch["images"].to(dev) if self.uses_images else None
        features = self.encode(images, batch["proprio"].to(dev), batch["instruction"])
        return self.head.loss(features, actions.to(dev).float())

    # ------------------------------------------------------------------ inference
    def preprocess_images(self, images: np.ndarray | torch.Tensor) -> torch.Tensor:
        """Upright uint8 ``(B, N, H, W, 3)`` -> model input ``(B, N, 3, S, S)`` exactly as in training."""
        return self.processor.model_images(images)

    @torch.no_grad()
    def predict_chunk(
        self, images: torch.Tensor | None, proprio: torch.Tensor | np.ndarray, instructions: Sequence[str], *,
        num_steps: int | None = None, seeds: Sequence[int] | None = None, return_trajectory: bool = False,
    ) -> torch.Tensor | tuple[torch.Tensor, list[torch.Tensor]]:
        """The one prediction path: model images ``(B, N, 3, S, S)`` -> raw chunks ``(B, H, 7)`` (tensors).

        ``seeds``: one sampler seed per sample (reproducible whatever the batch split); ``None``: the
        global generator. Runs in eval mode and restores the previous mode.
        """
        b = self._check_inputs(images, proprio, instructions, channels_last=False)
        dev = self.device
        generator = None
        if seeds is not None:
            if len(seeds) != b:
                raise ValueError(f"noise seeds: expected {b} seeds, got {len(seeds)}")
            generator = [torch.Generator(device=dev).manual_seed(int(s)) for s in seeds]
        with self._eval_mode():
            if isinstance(proprio, np.ndarray):
                proprio = np.asarray(proprio, dtype=np.float32)
            proprio_t = torch.as_tensor(proprio)
            images_t = torch.as_tensor(images).to(dev) if self.uses_images else None
            features = self.encode(images_t, proprio_t.to(dev), list(instructions))
            return self.head.predict(features, num_steps=num_steps, generator=generator,
                                     return_trajectory=return_trajectory)

    @contextlib.contextmanager
    def _eval_mode(self) -> Iterator[None]:
        """Eval mode for one prediction, then the previous mode back. A policy that is already all in eval
        mode (every served or evaluated one) is left alone: ``eval()`` and ``train()`` each walk the ~570
        modules and cost 2.4 ms together, a sixth of a tiny policy's batch-1 call; looking costs 0.4 ms."""
        if not any(m.training for m in self.modules()):
            yield
            return
        was_training = self.training
        self.eval()
        try:
            yield
        finally:
            self.train(was_training)

    def predict_batch(self, batch: dict[str, Any], *, num_steps: int | None = None,
                      seeds: Sequence[int] | None = None, return_trajectory: bool = False):
        """:meth:`predict_chunk` on a batch of the training format (``collate_batch``'s)."""
        return self.predict_chunk(batch.get("images"), batch["proprio"], batch["instruction"], num_steps=num_steps,
                                  seeds=seeds, return_trajectory=return_trajectory)

    def predict_action_chunk(
        self, batch: dict[str, Any], num_steps: int | None = None, return_trajectory: bool = False
    ) -> np.ndarray | tuple[np.ndarray, list[np.ndarray]]:
        """Upright observations (the harness's batch) -> ``(B, chunk, 7)`` float32 raw LIBERO actions.

        The privileged-state condition reads the objects' poses from ``batch["privileged"]`` and no frame."""
        proprio_np = np.asarray(batch["proprio"], dtype=np.float32)
        if self.needs_privileged_state:
            proprio_np = self.processor.state_proprio(proprio_np, batch.get("privileged"))
        self._check_batch(batch, channels_last=True, proprio=proprio_np)
        images = self.processor.model_images(batch["images"]) if self.uses_images else None
        proprio = torch.as_tensor(proprio_np)
        out = self.predict_chunk(images, proprio, batch["instruction"], num_steps=num_steps,
                                 seeds=batch.get("noise_seed"), return_trajectory=return_trajectory)
        if return_trajectory:
            chunk, traj = out
            return chunk.float().cpu().numpy(), [t.float().cpu().numpy() for t in traj]
        return out.float().cpu().numpy()

    # ------------------------------------------------------------------ persistence (layout: policy_dir.py)
    def _own_state_dict(self) -> dict[str, torch.Tensor]:
        sd = {f"adapter.{k}": v for k, v in self.adapter.state_dict().items()}
        sd.update({f"head.{k}": v for k, v in self.head.state_dict().items()})
        return {k: v.detach().contiguous().cpu() for k, v in sd.items()}

    def save_pretrained(self, directory: str | Path, metadata: dict[str, Any] | None = None) -> Path:
        """Write the policy directory atomically; ``metadata`` (JSON-able) is kept for provenance."""
        return write_policy_dir(directory, to_dict(self.config), self._own_state_dict(), self.stats,
                                write_extra=lambda tmp: save_backbone(self.backbone, tmp), metadata=metadata)

    def export_oft(self, directory: str | Path, step: int | str, ddp_prefix: bool = False) -> dict[str, Path]:
        """Write the l1 head and the proprio projector in OFT's ``*--<step>_checkpoint.pt`` layout."""
        if self.config.head_name != "l1" or self.config.adapter_proj_dim or self.config.backbone.is_state_encoder:
            raise ValueError(f"export_oft: OFT's layout holds an l1 head on a VLA's raw slot features; this policy has "
                             f"head {self.config.head_name!r}, adapter_proj_dim {self.config.adapter_proj_dim}, "
                             f"backbone {self.config.backbone.name!r}")
        return save_oft_components(self.head, self.backbone.proprio_projector, directory, step, ddp_prefix)

    @classmethod
    def from_pretrained(cls, directory: str | Path, map_location: str | torch.device = "cpu") -> "VLAPolicy":
        """Rebuild from a policy directory and load strictly; a missing file or tensor is an error."""
        files = read_policy_dir(directory)
        config = load_policy_config(files.policy_section, files.directory / CONFIG_FILE)
        check_statistics(files.stats, config, files.directory / STATS_FILE)
        policy = cls(config, files.stats, backbone=load_backbone(config.backbone, files.directory))
        for prefix, module in (("adapter.", policy.adapter), ("head.", policy.head)):
            part = files.weights_with_prefix(prefix)
            if prefix == "head." and config.head_name == "l1":  # directories from before OFT's names
                part = migrate_legacy_l1_names(part, str(files.directory / WEIGHTS_FILE))
            missing, unexpected = module.load_state_dict(part, strict=False)
            if missing or unexpected:
                raise KeyError(f"{files.directory / WEIGHTS_FILE}: {prefix[:-1]} weights do not match the config: "
                               f"missing {sorted(missing)}, unexpected {sorted(unexpected)}")
        return policy.to(map_location)


def load_policy_config(section: dict[str, Any], path: Path) -> PolicyConfig:
    """A ``config.json``'s ``policy`` section -> :class:`PolicyConfig`; a shape contradiction names the file."""
    try:
        return from_dict(PolicyConfig, section, f"{path}:policy")
    except ShapeMismatch as err:
        raise ShapeMismatch(f"{path}: {err}") from None


def check_statistics(stats: DatasetStatistics, config: PolicyConfig, path: Path) -> None:
    """The statistics file must describe actions and proprio of the config's dimensions."""
    check_equal(str(path), "action.dim", stats.action.dim, config.action_dim, "config.json policy.action_dim")
    check_equal(str(path), "proprio.dim", stats.proprio.dim, config.proprio_dim,
                "config.json policy.backbone.proprio_dim")
