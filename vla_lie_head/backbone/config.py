"""``BackboneConfig``: what the policy config says about the backbone.

The *architecture* (ViT shapes, LLM width, tokenizer) is not in here: it is picked by ``name`` from
``backbone.registry`` (random-init ``tiny``/``mid``) or read from the checkpoint's ``config.json``
(``openvla-7b``), so one saved policy config can never disagree with the weights it points at.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from vla_lie_head.contract import DEFAULT_SHAPES
from vla_lie_head.utils.config import from_dict, to_dict

ATTN_IMPLEMENTATIONS = ("eager", "sdpa")
PREFIX_ATTENTION = ("causal", "bidirectional")
SLOT_READOUTS = ("slot", "previous")
DTYPES = ("float32", "bfloat16", "float16", "float64")


@dataclass
class BackboneConfig:
    """Backbone settings; ``name`` selects an entry of ``backbone.registry.ARCHITECTURES``."""

    name: str = "tiny"
    checkpoint_path: str | None = None  # OpenVLA checkpoint directory (needed by ``openvla-7b``)
    # The defaults are the contract's (vla_lie_head.contract); a policy checks them against its own shapes.
    num_images: int = DEFAULT_SHAPES.num_images  # third-person + wrist
    proprio_dim: int = DEFAULT_SHAPES.proprio_dim
    num_action_slots: int = DEFAULT_SHAPES.num_slots  # chunk_size x action_dim
    image_size: int = DEFAULT_SHAPES.image_size
    lora_rank: int = 32
    lora_alpha: int = 16
    lora_dropout: float = 0.0
    use_lora: bool = True
    attn_implementation: str = "sdpa"
    seed: int = 0
    dtype: str | None = None  # None: the architecture's own (float32 for tiny/mid, the checkpoint's for 7b)
    # "causal": the prefix stays causal, only the slots see each other (the design's choice);
    # "bidirectional": every real token sees every real token (what OFT's patched transformers does at eval).
    prefix_attention: str = "causal"
    # Which hidden states feed the adapter for the S action slots: "slot" = the slots' own (a1 .. aS);
    # "previous" = the state one position earlier (last prompt token, a1 .. a_{S-1}), OFT's next-token
    # alignment (finetune.py slices [:, num_patches:-1] against labels[:, 1:]; predict_action the same).
    slot_readout: str = "slot"

    def __post_init__(self) -> None:
        from vla_lie_head.backbone.registry import ARCHITECTURES

        if self.name not in ARCHITECTURES:
            raise ValueError(f"BackboneConfig.name: unknown backbone {self.name!r}; known: {sorted(ARCHITECTURES)}")
        if self.attn_implementation not in ATTN_IMPLEMENTATIONS:
            raise ValueError(
                f"BackboneConfig.attn_implementation: {self.attn_implementation!r}, expected one of "
                f"{list(ATTN_IMPLEMENTATIONS)}"
            )
        if self.prefix_attention not in PREFIX_ATTENTION:
            raise ValueError(f"BackboneConfig.prefix_attention: {self.prefix_attention!r}, expected one of "
                             f"{list(PREFIX_ATTENTION)}")
        if self.slot_readout not in SLOT_READOUTS:
            raise ValueError(f"BackboneConfig.slot_readout: {self.slot_readout!r}, expected one of "
                             f"{list(SLOT_READOUTS)}")
        if self.dtype is not None and self.dtype not in DTYPES:
            raise ValueError(f"BackboneConfig.dtype: {self.dtype!r}, expected None or one of {list(DTYPES)}")
        for field_name in ("num_images", "proprio_dim", "num_action_slots", "image_size", "lora_rank"):
            value = getattr(self, field_name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"BackboneConfig.{field_name}: expected a positive int, got {value!r}")
        if not 0.0 <= float(self.lora_dropout) < 1.0:
            raise ValueError(f"BackboneConfig.lora_dropout: expected a value in [0, 1), got {self.lora_dropout!r}")

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None) -> "BackboneConfig":
        return from_dict(cls, data, "BackboneConfig")

    def to_dict(self) -> dict[str, Any]:
        return to_dict(self)
