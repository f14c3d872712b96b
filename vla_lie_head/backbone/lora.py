"""LoRA on the backbone with peft, OFT's recipe: rank 32, alpha 16, all linear layers, no dropout,
Gaussian init (``lora_B`` starts at zero, so applying LoRA leaves the outputs unchanged).

peft's ``target_modules="all-linear"`` means every ``nn.Linear`` except the model's output layer
(``get_output_embeddings()``, here ``language_model.lm_head``) — but peft can find that layer only on
a transformers ``PreTrainedModel``, and ``VLABackbone`` is a plain module. So the same set is listed
explicitly, minus two groups that must stay plain: the proprio projector (trained in full, as in OFT)
and the ViT parts whose output never reaches the features (the last block of each ViT, SigLIP's
attention pool): LoRA weights there would get no gradient and make DDP fail unless it searches for
unused parameters.

The adapter is injected in place (``peft.inject_adapter_in_model``) so the backbone stays a
``VLABackbone`` with the same API; it is saved in peft's adapter format (``adapter_config.json`` +
``adapter_model.safetensors`` holding ``get_peft_model_state_dict``).
"""

from __future__ import annotations

from pathlib import Path

from peft import LoraConfig, get_peft_model_state_dict, inject_adapter_in_model, set_peft_model_state_dict
from safetensors.torch import load_file, save_file
import torch
from torch import nn

from vla_lie_head.backbone.config import BackboneConfig
from vla_lie_head.utils.finite import check_finite_tensors

ADAPTER_CONFIG = "adapter_config.json"
ADAPTER_WEIGHTS = "adapter_model.safetensors"


def lora_target_modules(backbone: nn.Module) -> list[str]:
    """Full names of the linear layers that get LoRA (see the module docstring for what is left out)."""
    skip = [f"vision_backbone.{p}" for p in backbone.vision_backbone.unused_module_prefixes()]
    skip += ["language_model.lm_head", "proprio_projector"]
    out = []
    for name, module in backbone.named_modules():
        if isinstance(module, nn.Linear) and not any(name == s or name.startswith(s + ".") for s in skip):
            out.append(name)
    return sorted(out)


def lora_config(backbone: nn.Module, cfg: BackboneConfig) -> LoraConfig:
    return LoraConfig(
        r=cfg.lora_rank, lora_alpha=cfg.lora_alpha, lora_dropout=cfg.lora_dropout,
        target_modules=lora_target_modules(backbone), init_lora_weights="gaussian", bias="none",
    )


def has_lora(backbone: nn.Module) -> bool:
    return getattr(backbone, "lora_config", None) is not None


def apply_lora(backbone: nn.Module, cfg: BackboneConfig | None = None, *,
               config: LoraConfig | None = None) -> nn.Module:
    """Inject LoRA in place; afterwards only the LoRA factors and the proprio projector require grad.

    ``lora_A`` is drawn from ``cfg.seed`` (not the global RNG), so a run is reproducible from its config.
    """
    if has_lora(backbone):
        raise RuntimeError("apply_lora: this backbone already has a LoRA adapter")
    cfg = cfg or backbone.config
    config = config or lora_config(backbone, cfg)
    with torch.random.fork_rng(devices=[]):  # lora_A's Gaussian init: a function of the seed
        torch.manual_seed(cfg.seed + 2)
        inject_adapter_in_model(config, backbone, adapter_name="default")
    for name, param in backbone.named_parameters():
        param.requires_grad_(".lora_" in name or name.startswith("proprio_projector."))
        if ".lora_" in name and param.dtype in (torch.float16, torch.bfloat16):
            param.data = param.data.float()  # as get_peft_model's autocast_adapter_dtype: train LoRA in fp32
    backbone.lora_config = config
    return backbone


def save_lora(backbone: nn.Module, directory: str | Path) -> None:
    if not has_lora(backbone):
        raise RuntimeError("save_lora: the backbone has no LoRA adapter (call apply_lora first)")
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    backbone.lora_config.save_pretrained(str(directory))
    state = {k: v.detach().cpu().contiguous() for k, v in get_peft_model_state_dict(backbone).items()}
    save_file(state, str(directory / ADAPTER_WEIGHTS), metadata={"format": "pt"})


def load_lora(backbone: nn.Module, directory: str | Path) -> nn.Module:
    """Apply the adapter saved in ``directory`` and load its weights; every LoRA tensor must match."""
    directory = Path(directory)
    for name in (ADAPTER_CONFIG, ADAPTER_WEIGHTS):
        if not (directory / name).is_file():
            raise FileNotFoundError(f"{directory}: missing {name} (a LoRA adapter directory written by save_lora)")
    config = LoraConfig.from_pretrained(str(directory))
    apply_lora(backbone, config=config)
    state = load_file(str(directory / ADAPTER_WEIGHTS))
    check_finite_tensors(state, directory / ADAPTER_WEIGHTS)
    expected = set(get_peft_model_state_dict(backbone))
    missing, unexpected = sorted(expected - set(state)), sorted(set(state) - expected)
    if missing or unexpected:
        raise KeyError(f"{directory / ADAPTER_WEIGHTS}: missing LoRA tensors {missing[:20]} "
                       f"({len(missing)}), unexpected {unexpected[:20]} ({len(unexpected)})")
    result = set_peft_model_state_dict(backbone, state)
    if getattr(result, "unexpected_keys", None):
        raise KeyError(f"{directory / ADAPTER_WEIGHTS}: peft could not place {sorted(result.unexpected_keys)[:20]}")
    return backbone
