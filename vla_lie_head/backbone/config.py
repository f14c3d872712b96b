"""``BackboneConfig``: what the policy config says about the backbone.

The *architecture* (ViT shapes, LLM width, tokenizer) is not in here: it is picked by ``name`` from
``backbone.registry`` (random-init ``tiny``/``mid``) or read from the checkpoint's ``config.json``
(``openvla-7b``), so one saved policy config can never disagree with the weights it points at.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from vla_lie_head.contract import DEFAULT_SHAPES
from vla_lie_head.utils.config import from_dict, to_dict

ATTN_IMPLEMENTATIONS = ("eager", "sdpa")
PREFIX_ATTENTION = ("causal", "bidirectional")
SLOT_READOUTS = ("slot", "previous")
DTYPES = ("float32", "bfloat16", "float16", "float64")
# The privileged-state condition's encoder (backbone/state_encoder.py): an MLP over the robot proprio and the
# objects' poses in place of the VLA, trained in full; the adapter and heads are the VLA's.
STATE_ENCODER = "state-mlp"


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
    # name == STATE_ENCODER only: the objects whose poses (data/object_state.py) follow the 8-dim robot proprio
    # (training fills them in from the data), and the MLP's width and depth
    state_objects: list[str] = field(default_factory=list)
    state_hidden_dim: int = 128
    state_num_layers: int = 3

    @property
    def is_state_encoder(self) -> bool:
        return self.name == STATE_ENCODER

    def __post_init__(self) -> None:
        from vla_lie_head.backbone.registry import ARCHITECTURES

        if self.name not in ARCHITECTURES and not self.is_state_encoder:
            raise ValueError(f"BackboneConfig.name: unknown backbone {self.name!r}; known: "
                             f"{sorted([*ARCHITECTURES, STATE_ENCODER])}")
        if self.is_state_encoder:
            self._check_state_encoder()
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

    def _check_state_encoder(self) -> None:
        from vla_lie_head.contract import OBJECT_POSE_DIM as POSE_DIM
        from vla_lie_head.contract import PROPRIO_DIM

        if self.use_lora:
            raise ValueError(f"BackboneConfig.use_lora: the {STATE_ENCODER} encoder is trained in full; set "
                             "use_lora: false")
        if self.checkpoint_path:
            raise ValueError(f"BackboneConfig.checkpoint_path: {STATE_ENCODER} has no pretrained weights")
        for field_name in ("state_hidden_dim", "state_num_layers"):
            value = getattr(self, field_name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"BackboneConfig.{field_name}: expected a positive int, got {value!r}")
        if self.state_objects:
            want = PROPRIO_DIM + POSE_DIM * len(self.state_objects)
            if self.proprio_dim != want:
                raise ValueError(f"BackboneConfig.proprio_dim: {self.proprio_dim}, but the robot proprio "
                                 f"({PROPRIO_DIM}) and {len(self.state_objects)} object poses ({POSE_DIM} each) "
                                 f"make {want}")

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None) -> "BackboneConfig":
        return from_dict(cls, data, "BackboneConfig")

    def to_dict(self) -> dict[str, Any]:
        return to_dict(self)
