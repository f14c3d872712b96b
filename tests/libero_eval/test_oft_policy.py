"""``oft:<dir>``: a tiny checkpoint written in OpenVLA-OFT's exact file layout and tensor names loads with
nothing missing or unexpected and reproduces a reference forward pass written here from OFT's code.

Layout and names: ``vla-scripts/finetune.py`` (``action_head--<step>_checkpoint.pt``,
``proprio_projector--<step>_checkpoint.pt``, saved from DDP modules: ``module.`` prefixes),
``prismatic/models/action_heads.py`` / ``projectors.py`` (module structure), OpenVLA's HF shards + index.
The reference follows ``modeling_prismatic.predict_action``: ``[BOS, patches, proprio, prompt, 56 zeroed
action embeddings, EOS]``, every token attending every token, hidden states sliced from
``NUM_PATCHES + NUM_PROMPT_TOKENS``, ``L1RegressionActionHead`` on ``(B, 8, 7 D)``, ``_unnormalize_actions``.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch
from torch import nn

from libero_eval.config import EvalJobConfig
from libero_eval.oft_image import oft_preprocess
from libero_eval.oft_policy import load_oft_policy
from libero_eval.policies import load_policy
from vla_lie_head.backbone import BackboneConfig, build_backbone, save_openvla_style_checkpoint

PROMPT = "In: What action should the robot take to {}?\nOut:"
TASK = "Put both the alphabet soup and the tomato sauce in the basket"


class RefBlock(nn.Module):  # OFT's MLPResNetBlock, written from action_heads.py
    def __init__(self, d):
        super().__init__()
        self.ffn = nn.Sequential(nn.LayerNorm(d), nn.Linear(d, d), nn.ReLU())

    def forward(self, x):
        return x + self.ffn(x)


class RefMLPResNet(nn.Module):
    def __init__(self, blocks, d_in, d_hidden, d_out):
        super().__init__()
        self.layer_norm1, self.fc1, self.relu = nn.LayerNorm(d_in), nn.Linear(d_in, d_hidden), nn.ReLU()
        self.mlp_resnet_blocks = nn.ModuleList([RefBlock(d_hidden) for _ in range(blocks)])
        self.layer_norm2, self.fc2 = nn.LayerNorm(d_hidden), nn.Linear(d_hidden, d_out)

    def forward(self, x):
        x = self.relu(self.fc1(self.layer_norm1(x)))
        for b in self.mlp_resnet_blocks:
            x = b(x)
        return self.fc2(self.layer_norm2(x))


class RefL1Head(nn.Module):  # L1RegressionActionHead(input_dim=D, hidden_dim=D, action_dim=7)
    def __init__(self, d):
        super().__init__()
        self.model = RefMLPResNet(2, d * 7, d, 7)


class RefProprio(nn.Module):  # ProprioProjector(llm_dim=D, proprio_dim=8)
    def __init__(self, d):
        super().__init__()
        self.fc1, self.fc2, self.act_fn1 = nn.Linear(8, d), nn.Linear(d, d), nn.GELU()

    def forward(self, p):
        return self.fc2(self.act_fn1(self.fc1(p)))


def _stats(rng):
    def dim(n, scale, mask=None):
        q01, q99 = -scale * rng.uniform(0.5, 1, n), scale * rng.uniform(0.5, 1, n)
        d = {"mean": ((q01 + q99) / 2).tolist(), "std": (q99 - q01).tolist(), "min": (q01 * 1.2).tolist(),
             "max": (q99 * 1.2).tolist(), "q01": q01.tolist(), "q99": q99.tolist()}
        if mask is not None:
            d["mask"] = mask
        return d
    return {"libero_10_no_noops": {"action": dim(7, 0.9, [True] * 6 + [False]), "proprio": dim(8, 0.3),
                                   "num_transitions": 1000, "num_trajectories": 10}}


def write_tiny_oft_checkpoint(path):
    """A tiny random checkpoint in OFT's exact file layout and tensor names (module-prefixed components)."""
    torch.manual_seed(0)
    backbone = build_backbone(BackboneConfig(name="tiny", image_size=224, seed=3))
    save_openvla_style_checkpoint(backbone, path, max_shard_bytes=400_000)
    d = backbone.hidden_size
    head, proprio = RefL1Head(d), RefProprio(d)
    for module, name in ((head, "action_head"), (proprio, "proprio_projector")):
        torch.save({f"module.{k}": v for k, v in module.state_dict().items()},  # saved from DDP
                   path / f"{name}--150000_checkpoint.pt")
    (path / "dataset_statistics.json").write_text(json.dumps(_stats(np.random.default_rng(0))))
    return path


@pytest.fixture(scope="module")
def oft_dir(tmp_path_factory):
    return write_tiny_oft_checkpoint(tmp_path_factory.mktemp("oft"))


def _obs(seed=0):
    rng = np.random.default_rng(seed)
    return {"images": rng.integers(0, 256, (1, 2, 256, 256, 3), dtype=np.uint8),
            "proprio": rng.normal(0, 0.3, (1, 8)).astype(np.float32), "instruction": [TASK]}


@torch.no_grad()
def _reference_chunk(path, obs):
    """OFT's predict_action, step by step, on the checkpoint's own modules (loaded here independently)."""
    from vla_lie_head.backbone.checkpoint import load_openvla_checkpoint

    vlm = load_openvla_checkpoint(path).eval()
    d = vlm.hidden_size
    head, proj = RefL1Head(d), RefProprio(d)
    for module, name in ((head, "action_head"), (proj, "proprio_projector")):
        state = torch.load(path / f"{name}--150000_checkpoint.pt", weights_only=True)
        module.load_state_dict({k.removeprefix("module."): v for k, v in state.items()})
    stats = json.loads((path / "dataset_statistics.json").read_text())["libero_10_no_noops"]
    tok = vlm.tokenizer
    ids = tok(PROMPT.format(TASK.lower()))["input_ids"]  # [BOS, prompt...]; tiny tokenizer: no 29871 rule
    n_prompt = len(ids) - 1
    ids = torch.tensor([ids + [1] * 56 + [tok.eos_token_id]])
    emb = vlm.language_model.get_input_embeddings()(ids)
    action = torch.zeros(ids.shape[1], dtype=torch.bool)
    action[n_prompt + 1: n_prompt + 57] = True
    emb = emb * ~action[None, :, None]
    pixels = torch.stack([torch.from_numpy(oft_preprocess(im)).permute(2, 0, 1) for im in obs["images"][0]])
    patches = vlm.projector(vlm.vision_backbone(pixels)).reshape(1, -1, d)
    p = stats["proprio"]
    q01, q99 = np.array(p["q01"]), np.array(p["q99"])
    prop = np.clip(2 * (obs["proprio"][0] - q01) / (q99 - q01 + 1e-8) - 1, -1, 1)
    patches = torch.cat([patches, proj(torch.tensor(prop, dtype=torch.float32))[None, None]], dim=1)
    seq = torch.cat([emb[:, :1], patches, emb[:, 1:]], dim=1)
    mask = torch.zeros(1, 1, seq.shape[1], seq.shape[1])  # bidirectional: every key allowed
    hidden = vlm.language_model.model(inputs_embeds=seq, attention_mask=mask).last_hidden_state
    n_patches = patches.shape[1]
    actions_hidden = hidden[:, n_patches + n_prompt: n_patches + n_prompt + 56]
    y = head.model(actions_hidden.reshape(1, 8, -1))[0].double().numpy()
    a = stats["action"]
    lo, hi, m = np.array(a["q01"]), np.array(a["q99"]), np.array(a["mask"])
    return np.where(m, 0.5 * (y + 1) * (hi - lo + 1e-8) + lo, y)


def test_oft_layout_loads_and_matches_the_reference_forward(oft_dir):
    pytest.importorskip("simplejpeg")  # OFT's JPEG decode (the libero extra)
    policy = load_oft_policy(oft_dir)  # strict: raises on any missing/unexpected tensor
    chunk = policy.predict_action_chunk(_obs())
    ref = _reference_chunk(oft_dir, _obs())
    assert chunk.shape == (1, 8, 7)
    np.testing.assert_allclose(chunk[0], ref, rtol=1e-4, atol=1e-5)
    assert policy.gripper_convention == "oft"
    # the harness's entry point gives the same policy
    lp = load_policy(f"oft:{oft_dir}")
    np.testing.assert_allclose(lp.policy.predict_action_chunk(_obs()), chunk, rtol=0, atol=0)
    assert lp.group == "oft-l1"
    # the comparison discriminates: the project's other readout or causal attention miss the reference
    for field, value in (("slot_readout", "slot"), ("prefix_attention", "causal")):
        cfg = policy.backbone.config
        old, _ = getattr(cfg, field), setattr(cfg, field, value)
        assert np.abs(policy.predict_action_chunk(_obs())[0] - ref).max() > 1e-3
        setattr(cfg, field, old)


def _broken(src, dst, fn):
    shutil.copytree(src, dst)
    fn(dst)
    return dst


@pytest.mark.parametrize("what, match", [
    ("config.json", "config.json"),
    ("dataset_statistics.json", "dataset_statistics.json"),
    ("model.safetensors.index.json", "model.safetensors.index.json"),
    ("tokenizer.json", "tokenizer"),
    ("action_head--150000_checkpoint.pt", "action_head--<step>_checkpoint.pt"),
    ("proprio_projector--150000_checkpoint.pt", "proprio_projector--<step>_checkpoint.pt"),
])
def test_every_missing_file_is_named(oft_dir, tmp_path, what, match):
    d = _broken(oft_dir, tmp_path / "c", lambda p: (p / what).unlink())
    with pytest.raises(FileNotFoundError, match=match.replace(".", r"\.").replace("<", ".").replace(">", ".")):
        load_oft_policy(d)


def test_a_missing_tensor_and_a_wrong_key_are_named(oft_dir, tmp_path):
    def drop(p):
        f = p / "action_head--150000_checkpoint.pt"
        s = torch.load(f, weights_only=True)
        del s["module.model.layer_norm2.bias"]
        torch.save(s, f)
    with pytest.raises(KeyError, match=r"model\.layer_norm2\.bias"):
        load_oft_policy(_broken(oft_dir, tmp_path / "a", drop))
    with pytest.raises(KeyError, match="libero_90"):
        load_oft_policy(oft_dir, unnorm_key="libero_90")
    with pytest.raises(KeyError, match="missing"):
        shard = sorted((oft_dir).glob("model-*.safetensors"))[0].name

        def cut(p):
            from safetensors.torch import load_file, save_file
            s = load_file(str(p / shard))
            s.pop(sorted(s)[0])
            save_file(s, str(p / shard))
        load_oft_policy(_broken(oft_dir, tmp_path / "b", cut))


def test_oft_policy_needs_the_oft_gripper_convention(capsys):
    import importlib.util
    from pathlib import Path

    script = Path(__file__).resolve().parents[2] / "scripts" / "eval_libero.py"
    spec = importlib.util.spec_from_file_location("eval_libero_cli", script)
    cli = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(cli)
    assert cli.main(["--policy", "oft:/nowhere", "--suite", "libero_10", "--out", "/tmp/unused"]) == 2
    assert "--gripper-convention oft" in capsys.readouterr().err
    with pytest.raises(ValueError, match="gripper-convention oft"):
        EvalJobConfig(policies=["oft:/nowhere"])
    assert EvalJobConfig(policies=["oft:/nowhere"], gripper_convention="oft").policies[0].path == "oft:/nowhere"


def test_bf16_runs_head_and_projector_in_the_llms_dtype_as_oft(oft_dir):
    pytest.importorskip("simplejpeg")  # OFT's JPEG decode (the libero extra)
    policy = load_oft_policy(oft_dir, dtype="bfloat16")
    assert policy.backbone.lm_dtype == torch.bfloat16
    assert policy.head.model.fc1.weight.dtype == torch.bfloat16                 # OFT: action_head.to(bfloat16)
    assert policy.backbone.proprio_projector.fc1.weight.dtype == torch.bfloat16  # OFT: proprio_projector too
    chunk = policy.predict_action_chunk(_obs())
    np.testing.assert_allclose(chunk[0], _reference_chunk(oft_dir, _obs()), atol=0.1)


def test_a_policy_exports_into_ofts_own_module_structure(tmp_path):
    from tests.policy.test_policy import _policy

    policy = _policy("l1", seed=4)
    files = policy.export_oft(tmp_path, 5, ddp_prefix=True)
    d = policy.backbone.hidden_size
    head, proj = RefL1Head(d), RefProprio(d)
    for module, key in ((head, "action_head"), (proj, "proprio_projector")):
        state = torch.load(files[key], weights_only=True)
        module.load_state_dict({k.removeprefix("module."): v for k, v in state.items()}, strict=True)
    x, p = torch.randn(3, 8, 7 * d), torch.randn(3, 8)
    with torch.no_grad():
        torch.testing.assert_close(head.model(x), policy.head(x), rtol=0, atol=0)
        torch.testing.assert_close(proj(p), policy.backbone.proprio_projector(p), rtol=0, atol=0)


def test_batching_episodes_changes_nothing(oft_dir):
    pytest.importorskip("simplejpeg")  # OFT's JPEG decode (the libero extra)
    """OFT predicts one episode at a time; the harness batches workers (right padding, masked pad keys)."""
    policy = load_oft_policy(oft_dir)
    a, b = _obs(1), _obs(2)
    b["instruction"] = ["Open the top drawer and put the bowl inside"]  # a different prompt length
    both = {k: (np.concatenate([a[k], b[k]]) if k != "instruction" else a[k] + b[k]) for k in a}
    batched = policy.predict_action_chunk(both)
    np.testing.assert_allclose(batched[0], policy.predict_action_chunk(a)[0], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(batched[1], policy.predict_action_chunk(b)[0], rtol=1e-5, atol=1e-6)
