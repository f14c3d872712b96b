"""Save and rebuild a backbone inside a policy directory.

``dir/backbone.safetensors`` holds what the config cannot rebuild: the proprio projector always,
plus all base weights for a random-init architecture (``tiny``/``mid``); an ``openvla-7b``'s base
weights come back from ``cfg.checkpoint_path``. ``dir/backbone.json`` records which case was saved,
and ``dir/lora/`` holds the peft adapter when there is one. Loading is strict: a missing or extra
tensor raises naming it.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

from vla_lie_head.backbone.build import build_backbone
from vla_lie_head.backbone.checkpoint import base_state_dict
from vla_lie_head.backbone.config import BackboneConfig
from vla_lie_head.backbone.lora import has_lora, load_lora, save_lora
from vla_lie_head.backbone.model import VLABackbone
from vla_lie_head.backbone.registry import RANDOM_INIT
from vla_lie_head.utils.finite import check_finite_tensors

WEIGHTS_FILE = "backbone.safetensors"
META_FILE = "backbone.json"
LORA_DIR = "lora"


def _saves_base(cfg: BackboneConfig) -> bool:
    return cfg.name in RANDOM_INIT or cfg.is_state_encoder


def _save_state_encoder(encoder: torch.nn.Module, directory: Path) -> None:
    """Every weight (nothing is frozen or pretrained); ``backbone.json`` names the encoder and its sizes."""
    save_file({k: v.detach().cpu().contiguous() for k, v in encoder.state_dict().items()},
              str(directory / WEIGHTS_FILE), metadata={"format": "pt"})
    cfg = encoder.config
    meta = {"name": cfg.name, "base_weights": True, "lora": False,
            "state_encoder": {"proprio_dim": cfg.proprio_dim, "hidden_dim": cfg.state_hidden_dim,
                              "num_layers": cfg.state_num_layers, "objects": list(cfg.state_objects)}}
    (directory / META_FILE).write_text(json.dumps(meta, indent=2) + "\n")


def _load_state_encoder(cfg: BackboneConfig, directory: Path, meta: dict,
                        device: str | torch.device | None) -> torch.nn.Module:
    want = {"proprio_dim": cfg.proprio_dim, "hidden_dim": cfg.state_hidden_dim, "num_layers": cfg.state_num_layers,
            "objects": list(cfg.state_objects)}
    if meta.get("state_encoder") != want:
        raise ValueError(f"{directory / META_FILE}: saved encoder {meta.get('state_encoder')} differs from the "
                         f"config's {want}")
    encoder = build_backbone(cfg, device=device)
    state = load_file(str(directory / WEIGHTS_FILE), device=str(next(encoder.parameters()).device))
    check_finite_tensors(state, directory / WEIGHTS_FILE)
    missing, unexpected = sorted(set(encoder.state_dict()) - set(state)), sorted(set(state) - set(encoder.state_dict()))
    if missing or unexpected:
        raise KeyError(f"{directory / WEIGHTS_FILE}: missing tensors {missing}, unexpected {unexpected}")
    encoder.load_state_dict(state)
    return encoder


def save_backbone(backbone: VLABackbone, directory: str | Path) -> None:
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    if backbone.config.is_state_encoder:
        _save_state_encoder(backbone, directory)
        return
    state = base_state_dict(backbone)
    if not _saves_base(backbone.config):
        state = {k: v for k, v in state.items() if k.startswith("proprio_projector.")}
    save_file({k: v.detach().cpu().contiguous() for k, v in state.items()}, str(directory / WEIGHTS_FILE),
              metadata={"format": "pt"})
    meta = {"name": backbone.config.name, "base_weights": _saves_base(backbone.config), "lora": has_lora(backbone),
            "openvla_config": backbone.spec.raw}
    (directory / META_FILE).write_text(json.dumps(meta, indent=2) + "\n")
    if has_lora(backbone):
        save_lora(backbone, directory / LORA_DIR)


def load_backbone(cfg: BackboneConfig | dict, directory: str | Path, *,
                  device: str | torch.device | None = None) -> VLABackbone:
    """Rebuild what ``save_backbone`` wrote (with LoRA if it was saved with LoRA)."""
    if isinstance(cfg, dict):
        cfg = BackboneConfig.from_dict(cfg)
    directory = Path(directory)
    for name in (WEIGHTS_FILE, META_FILE):
        if not (directory / name).is_file():
            raise FileNotFoundError(f"{directory}: missing {name} (written by save_backbone)")
    meta = json.loads((directory / META_FILE).read_text())
    if meta.get("name") != cfg.name:
        raise ValueError(f"{directory / META_FILE}: saved backbone is {meta.get('name')!r}, config asks for "
                         f"{cfg.name!r}")
    if bool(meta.get("lora")) != bool(cfg.use_lora):
        raise ValueError(f"{directory / META_FILE}: saved with lora={meta.get('lora')} but BackboneConfig.use_lora "
                         f"is {cfg.use_lora}")
    if cfg.is_state_encoder:
        return _load_state_encoder(cfg, directory, meta, device)  # type: ignore[return-value]
    base_cfg = cfg
    if _saves_base(cfg) and cfg.checkpoint_path:  # the saved weights replace the checkpoint's anyway
        base_cfg = BackboneConfig.from_dict({**cfg.to_dict(), "checkpoint_path": None})
    backbone = build_backbone(base_cfg, device=device)
    backbone.config = cfg
    if meta.get("openvla_config") != backbone.spec.raw:
        raise ValueError(f"{directory / META_FILE}: the saved architecture differs from the one {cfg.name!r} "
                         f"builds now (registry or checkpoint config.json changed)")
    state = load_file(str(directory / WEIGHTS_FILE), device=str(next(backbone.parameters()).device))
    check_finite_tensors(state, directory / WEIGHTS_FILE)
    current = base_state_dict(backbone)
    expected = set(current) if _saves_base(cfg) else {k for k in current if k.startswith("proprio_projector.")}
    missing, unexpected = sorted(expected - set(state)), sorted(set(state) - expected)
    if missing or unexpected:
        raise KeyError(f"{directory / WEIGHTS_FILE}: missing tensors {missing[:20]} ({len(missing)}), "
                       f"unexpected {unexpected[:20]} ({len(unexpected)})")
    result = backbone.load_state_dict(state, strict=False)
    if result.unexpected_keys or (set(result.missing_keys) & expected):
        raise KeyError(f"{directory / WEIGHTS_FILE}: could not load {sorted(set(result.missing_keys) & expected)}")
    if meta.get("lora"):
        load_lora(backbone, directory / LORA_DIR)
    return backbone
