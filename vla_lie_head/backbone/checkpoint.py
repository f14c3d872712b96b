"""Load and write checkpoints in the Hugging Face layout of ``openvla/openvla-7b``.

A directory holds ``config.json`` (OpenVLA's fields), ``model-0000i-of-0000n.safetensors`` shards,
``model.safetensors.index.json`` (``weight_map``: tensor name -> shard) and the tokenizer files.
Tensor names are OpenVLA's: ``vision_backbone.featurizer.*`` (DINOv2), ``vision_backbone.fused_featurizer.*``
(SigLIP), ``projector.fc{1,2,3}.*``, ``language_model.model.*``, ``language_model.lm_head.weight``.
The one renaming: OpenVLA stores timm's LayerScale ``gamma`` as ``scale_factor`` (HF mangles
parameters named ``gamma``). ``proprio_projector`` is not part of OpenVLA and is initialized fresh.

Loading builds the model with empty (meta) base weights and assigns every tensor straight from its
shard (``safe_open``, one tensor at a time), so the 15 GB checkpoint is never in memory twice.
"""

from __future__ import annotations

import json
import re
import warnings
from pathlib import Path

import torch
from safetensors import safe_open
from safetensors.torch import save_file
from torch import nn

from vla_lie_head.backbone.config import BackboneConfig
from vla_lie_head.backbone.model import VLABackbone
from vla_lie_head.backbone.registry import ARCHITECTURES
from vla_lie_head.backbone.spec import PrismaticSpec
from vla_lie_head.backbone.tokenizer import load_tokenizer

INDEX_FILE = "model.safetensors.index.json"
SINGLE_FILE = "model.safetensors"
NOT_IN_OPENVLA = ("proprio_projector.",)  # OFT's additions: trained from scratch
_LORA_PARTS = (".lora_A.", ".lora_B.", ".lora_embedding_A.", ".lora_embedding_B.", ".lora_magnitude_vector.")


TORCH_DTYPES = {"float32": torch.float32, "bfloat16": torch.bfloat16, "float16": torch.float16,
                "float64": torch.float64}


def resolve_dtype(cfg: BackboneConfig, spec: PrismaticSpec) -> torch.dtype:
    """The weights' dtype: ``cfg.dtype`` if set, else what the checkpoint's config.json declares."""
    name = cfg.dtype or spec.torch_dtype
    if name not in TORCH_DTYPES:
        raise ValueError(f"dtype {name!r} (from BackboneConfig.dtype or config.json torch_dtype) is not one of "
                         f"{sorted(TORCH_DTYPES)}")
    return TORCH_DTYPES[name]


def to_openvla_name(name: str) -> str:
    """Our tensor name -> OpenVLA's (timm's LayerScale ``gamma`` is stored as ``scale_factor``)."""
    if name.startswith("vision_backbone."):
        return re.sub(r"\.(ls[12])\.gamma$", r".\1.scale_factor", name)
    return name


def base_state_dict(model: nn.Module) -> dict[str, torch.Tensor]:
    """The model's persistent tensors under their base names: LoRA factors dropped, ``base_layer`` folded."""
    out = {}
    for name, tensor in model.state_dict().items():
        if any(part in name for part in _LORA_PARTS):
            continue
        out[name.replace(".base_layer.", ".")] = tensor
    return out


def _format_names(names: list[str], limit: int = 20) -> str:
    names = sorted(names)
    more = f" ... and {len(names) - limit} more" if len(names) > limit else ""
    return ", ".join(names[:limit]) + more


def _shard_files(path: Path) -> dict[str, list[str] | None]:
    """``{shard file: its tensor names (from the index) or None (read them from the file)}``."""
    index = path / INDEX_FILE
    if index.is_file():
        weight_map = json.loads(index.read_text()).get("weight_map")
        if not isinstance(weight_map, dict) or not weight_map:
            raise ValueError(f"{index}: expected a non-empty 'weight_map' mapping tensor names to shard files")
        shards: dict[str, list[str] | None] = {}
        for name, shard in weight_map.items():
            shards.setdefault(shard, []).append(name)
        for shard in shards:
            if not (path / shard).is_file():
                raise FileNotFoundError(f"{index}: lists shard {shard!r}, which is not in {path}")
        return dict(sorted(shards.items()))
    if (path / SINGLE_FILE).is_file():
        return {SINGLE_FILE: None}
    raise FileNotFoundError(f"{path}: no {INDEX_FILE} (sharded checkpoint) and no {SINGLE_FILE}")


def _assign(model: nn.Module, name: str, tensor: torch.Tensor) -> None:
    module_name, _, leaf = name.rpartition(".")
    module = model.get_submodule(module_name)
    if leaf in module._parameters:
        old = module._parameters[leaf]
        module._parameters[leaf] = nn.Parameter(tensor, requires_grad=old.requires_grad)
    else:
        module._buffers[leaf] = tensor


def _init_missing(model: nn.Module, names: list[str], device: torch.device, dtype: torch.dtype) -> None:
    """``strict=False`` only: give missing tensors a plain init (normal(0.02) matrices, zero biases, unit norms)."""
    params = dict(model.named_parameters())
    for name in names:
        old = params[name] if name in params else model.get_buffer(name)
        t = torch.empty(old.shape, device=device, dtype=dtype)
        if t.ndim >= 2 or name.endswith(("pos_embed", "cls_token", "reg_token", "latent")):
            nn.init.normal_(t, std=0.02)
        elif name.endswith("bias"):
            nn.init.zeros_(t)
        else:
            nn.init.ones_(t)
        _assign(model, name, t)


def load_openvla_checkpoint(path: str | Path, strict: bool = True, *, cfg: BackboneConfig | None = None,
                            device: str | torch.device | None = None,
                            dtype: torch.dtype | None = None) -> VLABackbone:
    """Build the backbone described by ``path/config.json`` and fill it from the shards.

    Every model tensor must come from the checkpoint and every checkpoint tensor must land in the
    model; otherwise this raises naming them (``strict=False``: warns with the lists instead).
    ``cfg`` defaults to one matching the checkpoint (``name`` from its ``vla_lie_head`` section,
    else ``openvla-7b``); ``dtype`` defaults to ``cfg.dtype`` or the checkpoint's ``torch_dtype``.
    """
    path = Path(path)
    config_file = path / "config.json"
    if not config_file.is_file():
        raise FileNotFoundError(f"{path}: not an OpenVLA checkpoint directory (no config.json)")
    spec = PrismaticSpec.from_openvla_config(json.loads(config_file.read_text()), str(config_file))
    if cfg is None:
        if spec.architecture not in ARCHITECTURES:
            raise ValueError(f"{config_file}: vla_lie_head.architecture {spec.architecture!r} is not one of "
                             f"{sorted(ARCHITECTURES)}")
        cfg = BackboneConfig(name=spec.architecture, checkpoint_path=str(path), image_size=spec.image_size)
    elif cfg.name != spec.architecture:
        raise ValueError(f"{config_file}: holds a {spec.architecture!r} backbone but BackboneConfig.name is "
                         f"{cfg.name!r}")
    dtype = dtype or resolve_dtype(cfg, spec)
    device = torch.device(device) if device is not None else torch.device("cpu")
    model = VLABackbone(cfg, spec, load_tokenizer(path), empty_weights=True)

    expected = {to_openvla_name(k): k for k in base_state_dict(model) if not k.startswith(NOT_IN_OPENVLA)}
    shapes = {k: tuple(v.shape) for k, v in base_state_dict(model).items()}
    seen, unexpected, bad_shapes = set(), [], []
    for shard in _shard_files(path):
        with safe_open(str(path / shard), framework="pt", device=str(device)) as f:
            for key in f.keys():
                if key not in expected:
                    unexpected.append(key)
                    continue
                ours = expected[key]
                tensor = f.get_tensor(key)
                if tuple(tensor.shape) != shapes[ours]:
                    bad_shapes.append(f"{key}: checkpoint {tuple(tensor.shape)} vs model {shapes[ours]}")
                    continue
                _assign(model, ours, tensor.to(dtype=dtype) if tensor.is_floating_point() else tensor)
                seen.add(key)
    if bad_shapes:
        raise ValueError(f"{path}: {len(bad_shapes)} tensor(s) have the wrong shape: {_format_names(bad_shapes)}")
    missing = sorted(set(expected) - seen)
    if missing or unexpected:
        msg = (f"{path}: {len(missing)} missing tensor(s) [{_format_names(missing)}]; "
               f"{len(unexpected)} unexpected tensor(s) [{_format_names(unexpected)}]")
        if strict:
            raise KeyError(msg + " (pass strict=False to load anyway)")
        warnings.warn(msg + "; strict=False: missing tensors get a fresh init, unexpected ones are ignored")
        _init_missing(model, [expected[k] for k in missing], device, dtype)
    model.proprio_projector.to(device)  # stays float32: it is trained
    model.to(device)  # non-persistent buffers (RoPE frequencies, image statistics)
    leftovers = [n for n, t in list(model.named_parameters()) + list(model.named_buffers()) if t.is_meta]
    if leftovers:
        raise RuntimeError(f"{path}: tensors left uninitialized after loading: {_format_names(leftovers)}")
    return model


def save_openvla_style_checkpoint(backbone: VLABackbone, path: str | Path, *,
                                  max_shard_bytes: int = 4 * 1024**3) -> Path:
    """Write ``backbone``'s base weights (no LoRA, no proprio projector) in OpenVLA's layout.

    Shards are filled in name order up to ``max_shard_bytes`` each (tests use a small value to
    get several shards). Returns ``path``.
    """
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    state = {to_openvla_name(k): v.detach().to("cpu").contiguous().clone()
             for k, v in base_state_dict(backbone).items() if not k.startswith(NOT_IN_OPENVLA)}
    groups: list[dict[str, torch.Tensor]] = [{}]
    size = 0
    for name in sorted(state):
        nbytes = state[name].numel() * state[name].element_size()
        if groups[-1] and size + nbytes > max_shard_bytes:
            groups.append({})
            size = 0
        groups[-1][name] = state[name]
        size += nbytes
    weight_map, n = {}, len(groups)
    for i, group in enumerate(groups, start=1):
        shard = f"model-{i:05d}-of-{n:05d}.safetensors"
        save_file(group, str(path / shard), metadata={"format": "pt"})
        weight_map.update({name: shard for name in group})
    total = sum(t.numel() * t.element_size() for t in state.values())
    index = {"metadata": {"total_size": total}, "weight_map": dict(sorted(weight_map.items()))}
    (path / INDEX_FILE).write_text(json.dumps(index, indent=2) + "\n")
    config = dict(backbone.spec.raw)
    config["torch_dtype"] = str(backbone.lm_dtype).removeprefix("torch.")
    (path / "config.json").write_text(json.dumps(config, indent=2) + "\n")
    backbone.tokenizer.save_pretrained(str(path))
    return path
