"""An OpenVLA-OFT fine-tuned LIBERO checkpoint (e.g. ``moojink/openvla-7b-oft-finetuned-libero-10``) as a policy.

A local copy of the checkpoint directory is loaded into this project's own backbone and ``l1`` head
(no ``trust_remote_code``, no transformers fork). The directory holds, as OFT writes and releases it:

* ``config.json``, ``model.safetensors.index.json`` + ``model-0000i-of-0000n.safetensors`` (the merged
  OpenVLA-7B weights, OpenVLA's tensor names) and the Llama-2 tokenizer files;
* ``action_head--<step>_checkpoint.pt`` and ``proprio_projector--<step>_checkpoint.pt`` (state dicts, DDP
  ``module.`` prefixes stripped as OFT's ``load_component_state_dict`` does; names in ``vla_lie_head.oft_format``);
* ``dataset_statistics.json`` with the un-normalization key (``libero_10_no_noops`` for LIBERO-Long).

Inference follows OFT's ``get_vla_action`` / ``predict_action``: prompt
``In: What action should the robot take to {task.lower()}?\\nOut:`` plus token 29871, both images through
OFT's resize and 90%-area center crop (:mod:`.oft_image`), proprio ``BOUNDS_Q99``-normalized and clipped,
bidirectional attention, the head reading the states before each action slot, bf16 head and projector (as
OFT), raw (unclipped) un-normalization. The gripper comes out in OFT's [0, 1], 1 = open convention: run
the harness with ``--gripper-convention oft``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from vla_lie_head.backbone import BackboneConfig
from vla_lie_head.normalization import DatasetStatistics
from vla_lie_head.oft_format import ACTION_HEAD_PREFIX, PROPRIO_PREFIX, load_component, load_strict
from vla_lie_head.contract import DEFAULT_SHAPES
from vla_lie_head.policy import PolicyConfig, VLAPolicy
from vla_lie_head.processor import PolicyProcessor

from .oft_image import OFT_CROP_AREA, OFT_IMAGE_SIZE, oft_preprocess

OFT_UNNORM_KEY = "libero_10_no_noops"
POLICY_PREFIX = "oft:"
TOKENIZER_FILES = ("tokenizer.json", "tokenizer.model")


def find_component(directory: Path, prefix: str) -> Path:
    """The single ``<prefix>--<step>_checkpoint.pt`` of ``directory`` (OFT's ``find_checkpoint_file`` rule)."""
    found = sorted(p for p in directory.iterdir() if p.name.startswith(f"{prefix}--")
                   and p.name.endswith("_checkpoint.pt"))
    if len(found) != 1:
        raise FileNotFoundError(f"{directory}: expected exactly one {prefix}--<step>_checkpoint.pt, found "
                                f"{[p.name for p in found]}")
    return found[0]


def check_oft_directory(directory: str | Path) -> dict[str, Path]:
    """Every file an OFT checkpoint needs, or a clear error naming the missing one."""
    directory = Path(directory)
    if not directory.is_dir():
        raise FileNotFoundError(f"OFT checkpoint directory not found: {directory}")
    files = {"config": directory / "config.json", "statistics": directory / "dataset_statistics.json"}
    for what, path in files.items():
        if not path.is_file():
            raise FileNotFoundError(f"{directory}: missing {path.name} (an OFT checkpoint's {what})")
    index = directory / "model.safetensors.index.json"
    if not index.is_file() and not (directory / "model.safetensors").is_file():
        raise FileNotFoundError(f"{directory}: missing {index.name} and model.safetensors (the merged weights)")
    if not any((directory / f).is_file() for f in TOKENIZER_FILES):
        raise FileNotFoundError(f"{directory}: no tokenizer file ({' or '.join(TOKENIZER_FILES)})")
    files["action_head"] = find_component(directory, ACTION_HEAD_PREFIX)
    files["proprio_projector"] = find_component(directory, PROPRIO_PREFIX)
    return files


def oft_backbone_config(directory: Path, dtype: str | None = None) -> BackboneConfig:
    """OFT's LIBERO inference settings on the architecture the checkpoint's ``config.json`` names."""
    from vla_lie_head.backbone.spec import PrismaticSpec

    spec = PrismaticSpec.from_openvla_config(json.loads((directory / "config.json").read_text()),
                                             str(directory / "config.json"))
    return BackboneConfig(name=spec.architecture, checkpoint_path=str(directory), image_size=spec.image_size,
                          num_images=DEFAULT_SHAPES.num_images, proprio_dim=DEFAULT_SHAPES.proprio_dim,
                          num_action_slots=DEFAULT_SHAPES.num_slots, use_lora=False, dtype=dtype,
                          prefix_attention="bidirectional", slot_readout="previous")


def normalize_proprio_oft(proprio: torch.Tensor, stats) -> torch.Tensor:
    """OFT's ``normalize_proprio``: ``BOUNDS_Q99`` where the mask is set, then every dim clipped to [-1, 1]."""
    q01 = torch.as_tensor(np.asarray(stats.q01), dtype=torch.float64)
    q99 = torch.as_tensor(np.asarray(stats.q99), dtype=torch.float64)
    mask = torch.as_tensor(np.asarray(stats.mask, dtype=bool))
    x = proprio.double().cpu()
    y = torch.where(mask, 2.0 * (x - q01) / (q99 - q01 + 1e-8) - 1.0, x)
    return y.clamp(-1.0, 1.0).float()


class OFTProcessor(PolicyProcessor):
    """The processor's model side as OFT's evaluation code does it: its image pipeline and proprio clip."""

    def __init__(self, center_crop: bool = True) -> None:
        super().__init__(image_size=OFT_IMAGE_SIZE, crop_area=OFT_CROP_AREA if center_crop else 1.0)
        self.center_crop = center_crop

    @property
    def gripper_convention(self) -> str:
        return "oft"  # [0, 1] with 1 = open (the RLDS convention)

    def model_images(self, images: np.ndarray | torch.Tensor) -> torch.Tensor:
        x = np.asarray(images, dtype=np.uint8)
        b, n = x.shape[:2]
        out = np.stack([oft_preprocess(x[i, j], center_crop=self.center_crop) for i in range(b) for j in range(n)])
        return torch.from_numpy(out).permute(0, 3, 1, 2).reshape(b, n, 3, OFT_IMAGE_SIZE, OFT_IMAGE_SIZE)

    def normalize_proprio(self, proprio: torch.Tensor, stats) -> torch.Tensor:
        return normalize_proprio_oft(proprio, stats)


class OFTPolicy(VLAPolicy):
    """A :class:`VLAPolicy` whose processor is OFT's evaluation code's (:class:`OFTProcessor`)."""

    def make_processor(self, config: PolicyConfig) -> OFTProcessor:
        return OFTProcessor(center_crop=config.center_crop)


def load_oft_policy(directory: str | Path, device: str | torch.device = "cpu", unnorm_key: str = OFT_UNNORM_KEY,
                    dtype: str | None = None) -> OFTPolicy:
    """Load a local OFT checkpoint directory strictly; every missing file or tensor raises naming it."""
    directory = Path(directory)
    files = check_oft_directory(directory)
    stats = DatasetStatistics.load(files["statistics"], name=unnorm_key)
    from vla_lie_head.backbone.checkpoint import load_openvla_checkpoint

    cfg = oft_backbone_config(directory, dtype)
    if cfg.image_size != OFT_IMAGE_SIZE:
        raise ValueError(f"{files['config']}: image_sizes {cfg.image_size}; OFT's LIBERO pipeline feeds 224 px")
    backbone = load_openvla_checkpoint(directory, strict=True, cfg=cfg, device=device)
    config = PolicyConfig(backbone=cfg, head={"name": "l1", "clip_output": False}, chunk_size=DEFAULT_SHAPES.chunk_size,
                          action_dim=DEFAULT_SHAPES.action_dim, center_crop=True, crop_area=0.9)
    policy = OFTPolicy(config, stats, backbone=backbone)
    lm_dtype = backbone.lm_dtype
    head_names = {k for k in policy.head.state_dict() if k.startswith("model.")}
    load_strict(policy.head, load_component(files["action_head"]), str(files["action_head"]), expected=head_names)
    load_strict(backbone.proprio_projector, load_component(files["proprio_projector"]),
                str(files["proprio_projector"]))
    backbone.proprio_projector.to(dtype=lm_dtype)  # OFT runs both components in the LLM's dtype (bf16)
    policy.head.model.to(dtype=lm_dtype)
    return policy.to(device).eval()


def load_oft_policy_spec(spec: str, device: str = "cpu") -> tuple[OFTPolicy, dict[str, Any]]:
    """``oft:<dir>`` (optionally ``oft:<dir>@<unnorm_key>``) -> the policy and labels for the records."""
    body = spec[len(POLICY_PREFIX):]
    path, _, key = body.partition("@")
    if not path:
        raise ValueError(f"--policy {spec!r}: expected oft:<checkpoint directory>[@<unnorm_key>]")
    policy = load_oft_policy(path, device=device, unnorm_key=key or OFT_UNNORM_KEY)
    return policy, {"policy_id": Path(path).resolve().name, "group": "oft-l1"}
