"""Config validation, the architecture registry and reading OpenVLA config.json dicts."""

from __future__ import annotations

import pytest
import torch

from vla_lie_head.backbone import ARCHITECTURES, BackboneConfig, architecture_config
from vla_lie_head.backbone.checkpoint import base_state_dict
from vla_lie_head.backbone.model import VLABackbone
from vla_lie_head.backbone.spec import PrismaticSpec
from vla_lie_head.backbone.tokenizer import PromptTokenizer, byte_level_tokenizer


def test_registry_names():
    assert sorted(ARCHITECTURES) == ["mid", "openvla-7b", "tiny"]
    with pytest.raises(ValueError, match=r"unknown backbone 'huge'.*\['mid', 'openvla-7b', 'state-mlp', 'tiny'\]"):
        BackboneConfig(name="huge")


@pytest.mark.parametrize("field,value", [("attn_implementation", "flash"), ("num_images", 0), ("image_size", -1),
                                         ("dtype", "int8"), ("lora_dropout", 1.5)])
def test_bad_fields_are_named(field, value):
    with pytest.raises(ValueError, match=field):
        BackboneConfig(**{field: value})


def test_dict_round_trip_and_unknown_keys():
    cfg = BackboneConfig(name="mid", image_size=112, seed=3)
    assert BackboneConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(KeyError, match="lora_rnak"):
        BackboneConfig.from_dict({"lora_rnak": 8})


def _param_count(name: str) -> int:
    spec = PrismaticSpec.from_openvla_config(architecture_config(name))
    tok = byte_level_tokenizer()
    if spec.pad_token_id != tok.pad_token_id:  # 7b: shapes only, its Llama tokenizer is not needed for that
        spec.pad_token_id = tok.pad_token_id
    model = VLABackbone(BackboneConfig(name=name, checkpoint_path="unused"), spec, tok, empty_weights=True)
    return sum(t.numel() for k, t in base_state_dict(model).items() if not k.startswith("proprio_projector"))


def test_openvla_7b_dimensions_on_meta():
    spec = PrismaticSpec.from_openvla_config(architecture_config("openvla-7b"))
    llama = spec.llama_config("sdpa")
    assert (llama.hidden_size, llama.num_hidden_layers, llama.intermediate_size, llama.vocab_size) == (4096, 32, 11008,
                                                                                                       32064)
    assert spec.prompt_suffix_token_ids == [29871] and spec.tokenizer == "checkpoint"
    assert spec.prompt_template == "In: What action should the robot take to {instruction}?\nOut:"
    tok = byte_level_tokenizer()
    spec.pad_token_id = tok.pad_token_id
    model = VLABackbone(BackboneConfig(name="openvla-7b", checkpoint_path="unused"), spec, tok, empty_weights=True)
    vb = model.vision_backbone
    assert (vb.featurizer.embed_dim, vb.fused_featurizer.embed_dim, vb.embed_dim, vb.num_patches) == (1024, 1152, 2176,
                                                                                                      256)
    assert tuple(model.projector.fc1.weight.shape) == (4 * 2176, 2176)
    assert tuple(model.projector.fc2.weight.shape) == (4096, 4 * 2176)
    assert vb.featurizer.num_prefix_tokens == 5 and len(vb.featurizer.blocks) == 24 and len(vb.fused_featurizer.blocks) == 27
    n = sum(t.numel() for k, t in base_state_dict(model).items() if not k.startswith("proprio_projector"))
    assert 7.4e9 < n < 7.7e9


def test_mid_is_about_100m():
    assert 80e6 < _param_count("mid") < 120e6
    assert _param_count("tiny") < 1e6


@pytest.mark.parametrize("key,value,match", [
    ("use_fused_vision_backbone", False, "use_fused_vision_backbone"),
    ("arch_specifier", "no-align+gelu-mlp", "arch_specifier"),
    ("timm_model_ids", ["vit_large_patch14_reg4_dinov2.lvd142m"], "timm_model_ids"),
])
def test_spec_rejects_what_it_cannot_build(key, value, match):
    cfg = architecture_config("tiny")
    cfg[key] = value
    with pytest.raises(ValueError, match=match):
        PrismaticSpec.from_openvla_config(cfg, "my/config.json")


def test_spec_names_missing_keys_and_unknown_extension_keys():
    cfg = architecture_config("tiny")
    del cfg["text_config"]
    with pytest.raises(KeyError, match=r"my/config.json: missing key 'text_config'"):
        PrismaticSpec.from_openvla_config(cfg, "my/config.json")
    cfg = architecture_config("tiny")
    cfg["vla_lie_head"]["promt"] = "x"
    with pytest.raises(KeyError, match="promt"):
        PrismaticSpec.from_openvla_config(cfg)


def test_prompt_tokenizer_format_suffix_and_padding():
    tok = byte_level_tokenizer()
    pt = PromptTokenizer(tok, "In: {instruction}?\nOut:", [9, 9], tok.pad_token_id)
    assert pt.prompt("  Open The Drawer ") == "In: open the drawer?\nOut:"
    ids, lengths = pt(["ab", "abcd"])
    assert lengths.tolist() == [len("In: ab?\nOut:") + 2, len("In: abcd?\nOut:") + 2]
    assert ids[0, lengths[0] - 2: lengths[0]].tolist() == [9, 9]  # suffix appended after the prompt
    assert (ids[0, lengths[0]:] == tok.pad_token_id).all()  # then right padding
    assert ids[1, 0].item() == 3 + ord("I")  # BOS stripped: the backbone places it
    with pytest.raises(ValueError, match="instruction"):
        PromptTokenizer(tok, "no placeholder", [], tok.pad_token_id)


def test_image_normalization_per_vit():
    from vla_lie_head.backbone.vision import IMAGENET_MEAN, SIGLIP_MEAN, normalization_for

    assert normalization_for("vit_large_patch14_reg4_dinov2.lvd142m")[0] == IMAGENET_MEAN
    assert normalization_for("vit_so400m_patch14_siglip_224") == (SIGLIP_MEAN, (0.5, 0.5, 0.5))
    spec = PrismaticSpec.from_openvla_config(architecture_config("tiny", 28))
    model = VLABackbone(BackboneConfig(name="tiny", image_size=28), spec, byte_level_tokenizer())
    vb = model.vision_backbone
    seen = {}
    vb.featurizer.patch_embed.register_forward_hook(lambda m, i, o: seen.__setitem__("dino", i[0]))
    vb.fused_featurizer.patch_embed.register_forward_hook(lambda m, i, o: seen.__setitem__("siglip", i[0]))
    images = torch.full((1, 3, 28, 28), 255, dtype=torch.uint8)
    vb(images)
    torch.testing.assert_close(seen["siglip"], torch.ones(1, 3, 28, 28))
    expect = (1.0 - torch.tensor(IMAGENET_MEAN)) / torch.tensor((0.229, 0.224, 0.225))
    torch.testing.assert_close(seen["dino"][0, :, 0, 0], expect)
