"""``build_backbone(cfg)``: a random-init ``tiny``/``mid`` from the seed, ``openvla-7b`` from disk, or the
privileged-state condition's ``state-mlp`` encoder (``state_encoder.py``)."""

from __future__ import annotations

import torch

from vla_lie_head.backbone.checkpoint import load_openvla_checkpoint, resolve_dtype
from vla_lie_head.backbone.config import BackboneConfig
from vla_lie_head.backbone.model import VLABackbone
from vla_lie_head.backbone.registry import RANDOM_INIT, architecture_config
from vla_lie_head.backbone.spec import PrismaticSpec
from vla_lie_head.backbone.tokenizer import byte_level_tokenizer

def build_backbone(cfg: BackboneConfig | dict, *, device: str | torch.device | None = None) -> VLABackbone:
    """Build the backbone named by ``cfg.name``.

    With ``cfg.checkpoint_path`` the weights are loaded strictly from that OpenVLA-style directory
    (required for ``openvla-7b``); without it ``tiny``/``mid`` are initialized from ``cfg.seed``.
    """
    if isinstance(cfg, dict):
        cfg = BackboneConfig.from_dict(cfg)
    if cfg.is_state_encoder:  # the privileged-state condition (no VLA)
        from vla_lie_head.backbone.state_encoder import build_state_encoder

        return build_state_encoder(cfg, device)  # type: ignore[return-value]
    if cfg.checkpoint_path or cfg.name not in RANDOM_INIT:
        if not cfg.checkpoint_path:
            raise ValueError(f"BackboneConfig.checkpoint_path: backbone {cfg.name!r} loads its weights from a local "
                             f"OpenVLA checkpoint directory; set checkpoint_path (random init exists only for "
                             f"{list(RANDOM_INIT)})")
        return load_openvla_checkpoint(cfg.checkpoint_path, strict=True, cfg=cfg, device=device)
    spec = PrismaticSpec.from_openvla_config(architecture_config(cfg.name, cfg.image_size), f"registry:{cfg.name}")
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(cfg.seed)
        model = VLABackbone(cfg, spec, byte_level_tokenizer())
    dtype = resolve_dtype(cfg, spec)
    model.to(dtype=dtype)
    if dtype in (torch.float16, torch.bfloat16):
        model.proprio_projector.float()  # trained in full: keep fp32 weights (as the checkpoint loader does)
    if device is not None:
        model.to(device)
    return model
