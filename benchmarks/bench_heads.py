#!/usr/bin/env python
"""Chunk latency and parameter count of the registered heads on one backbone, printed as JSON.

    python benchmarks/bench_heads.py                                  # tiny and mid, batch 1 and 8, K = 10 and 50
    python benchmarks/bench_heads.py --backbones mid --batch-sizes 1 --device cuda --repeats 20

Per backbone config one backbone (random init, with LoRA as in evaluation) is built and shared by all
heads, so the heads are compared on the very same backbone. Timed, as medians over ``--repeats`` after
``--warmup`` untimed calls, under ``torch.no_grad``:

* ``backbone_ms``: ``policy.encode`` (images already preprocessed): the part every head shares;
* ``head_ms``: ``head.predict(features, num_steps=K)`` on cached features (the K-step loop for the
  score heads; one MLP pass for ``l1``, for which K does not matter);
* ``chunk_ms``: ``policy.predict_action_chunk`` end to end (preprocess + backbone + head + copy out),
  with per-sample noise seeds as the evaluator uses them.

``head_ratio_vs_euclidean`` is a score head's ``head_ms`` over the ``euclidean`` head's (issue 9's target for
``lie``: <= 1.2 at mid, batch 1, K = 10). ``--heads-only`` skips the backbone and end-to-end timings; ``--compare-reference`` also times ``lie`` /
``so3xr3`` with the samplers' reference path (``reference_path_head_ms``, as before the fused step).
``ratio_vs_l1`` is a score head's ``chunk_ms`` over the ``l1`` head's at the same backbone, batch and K
(the issue's target: <= 1.25 at K = 10 on ``mid``); ``head_ratio_vs_l1`` is the same for ``head_ms``;
``ratio_from_parts`` is ``(backbone_ms + head_ms) / (backbone_ms + l1 head_ms)``, steadier on a loaded
machine than the end-to-end ratio (which also times preprocessing and is timed separately per head).
Timings are interleaved across heads per repeat so machine-load drift hits every head alike.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from typing import Any, Callable

import numpy as np
import torch

from vla_lie_head.backbone import BackboneConfig, apply_lora, build_backbone
from vla_lie_head.heads import HEADS
from vla_lie_head.heads import samplers as _samplers
from vla_lie_head.normalization import DatasetStatistics, DimensionStatistics
from vla_lie_head.policy import PolicyConfig, VLAPolicy
from vla_lie_head.utils.config import to_dict


def _stats() -> DatasetStatistics:
    rng = np.random.default_rng(0)
    act = rng.uniform(-1, 1, (1000, 7)) * np.array([0.9, 0.9, 0.9, 0.3, 0.3, 0.3, 1.0])
    act[:, 6] = np.sign(act[:, 6])
    return DatasetStatistics(
        action=DimensionStatistics.from_samples(act, mask=np.array([True] * 6 + [False])),
        proprio=DimensionStatistics.from_samples(rng.normal(size=(1000, 8))),
        num_transitions=1000, num_trajectories=10, name="bench",
    )


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _time_ms(fn: Callable[[], Any], device: torch.device) -> float:
    _sync(device)
    t0 = time.perf_counter()
    fn()
    _sync(device)
    return (time.perf_counter() - t0) * 1e3


def _observation(b: int, image_size: int, seed: int = 0) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    return {
        "images": rng.integers(0, 256, (b, 2, image_size, image_size, 3), dtype=np.uint8),
        "proprio": rng.normal(size=(b, 8)).astype(np.float32),
        "instruction": ["put both the alphabet soup and the tomato sauce in the basket"] * b,
        "noise_seed": list(range(b)),
    }


def _reference(head: Any, features: torch.Tensor, k: int, generator: Any) -> Any:
    """head.predict through the samplers' reference path (no fused geometry step)."""
    _samplers.FUSED = False
    try:
        return head.predict(features, num_steps=k, generator=generator)
    finally:
        _samplers.FUSED = True


def bench_backbone(name: str, heads: list[str], head_overrides: dict[str, dict], batch_sizes: list[int],
                   steps: list[int], image_size: int, repeats: int, warmup: int, device: torch.device,
                   heads_only: bool = False, compare_reference: bool = False) -> dict:
    stats = _stats()
    bcfg = BackboneConfig(name=name, image_size=image_size, seed=0)
    backbone = apply_lora(build_backbone(bcfg), bcfg).to(device).eval()
    policies = {}
    for h in heads:
        torch.manual_seed(0)
        cfg = PolicyConfig(backbone=bcfg, head={"name": h, **head_overrides.get(h, {})})
        policies[h] = VLAPolicy(cfg, stats, backbone=backbone).to(device).eval()
    any_policy = policies[heads[0]]
    out: dict[str, Any] = {
        "backbone": name,
        "backbone_params": sum(p.numel() for p in backbone.parameters()),
        "hidden_size": int(backbone.hidden_size),
        "feature_dim": int(any_policy.adapter.feature_dim),
        "head_params": {h: policies[h].head.num_parameters() for h in heads},
        "head_configs": {h: to_dict(policies[h].config.head) for h in heads},
        "results": [],
    }
    for b in batch_sizes:
        obs = _observation(b, image_size)
        with torch.no_grad():
            images = any_policy.preprocess_images(obs["images"]).to(device)
            proprio = torch.as_tensor(obs["proprio"]).to(device)
            features = any_policy.encode(images, proprio, obs["instruction"])
        encode = lambda: any_policy.encode(images, proprio, obs["instruction"])  # noqa: E731
        for k in steps:
            gens = lambda: [torch.Generator(device=device).manual_seed(s) for s in range(b)]  # noqa: E731
            calls: dict[str, Callable[[], Any]] = {} if heads_only else {"backbone": encode}
            for h in heads:
                p = policies[h]
                calls[f"head:{h}"] = lambda p=p: p.head.predict(features, num_steps=k, generator=gens())
                if compare_reference and hasattr(getattr(p.head, "geometry", None), "sampler_step"):
                    calls[f"head:{h}@reference"] = lambda p=p: _reference(p.head, features, k, gens())
                if not heads_only:
                    calls[f"chunk:{h}"] = lambda p=p: p.predict_action_chunk(obs, num_steps=k)
            times: dict[str, list[float]] = {key: [] for key in calls}
            with torch.no_grad():
                for _ in range(warmup):
                    for fn in calls.values():
                        fn()
                for _ in range(repeats):
                    for key, fn in calls.items():
                        times[key].append(_time_ms(fn, device))
            med = {key: statistics.median(v) for key, v in times.items()}
            row: dict[str, Any] = {"batch_size": b, "num_steps": k, "heads": {}}
            if not heads_only:
                row["backbone_ms"] = round(med["backbone"], 3)
            l1_chunk, l1_head = med.get("chunk:l1"), med.get("head:l1")
            euc_head = med.get("head:euclidean")
            for h in heads:
                entry = {"head_ms": round(med[f"head:{h}"], 3)}
                if not heads_only:
                    entry["chunk_ms"] = round(med[f"chunk:{h}"], 3)
                if euc_head and h not in ("l1", "euclidean"):
                    entry["head_ratio_vs_euclidean"] = round(med[f"head:{h}"] / euc_head, 3)
                if f"head:{h}@reference" in med:
                    entry["reference_path_head_ms"] = round(med[f"head:{h}@reference"], 3)
                    if euc_head:
                        entry["reference_path_head_ratio_vs_euclidean"] = round(med[f"head:{h}@reference"] / euc_head, 3)
                if l1_chunk and h != "l1":
                    entry["ratio_vs_l1"] = round(med[f"chunk:{h}"] / l1_chunk, 4)
                    entry["head_ratio_vs_l1"] = round(med[f"head:{h}"] / l1_head, 3)
                    entry["ratio_from_parts"] = round(
                        (med["backbone"] + med[f"head:{h}"]) / (med["backbone"] + l1_head), 4)
                row["heads"][h] = entry
            out["results"].append(row)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--backbones", nargs="+", default=["tiny", "mid"])
    ap.add_argument("--heads", nargs="+", default=sorted(HEADS))
    ap.add_argument("--head-overrides", type=json.loads, default={},
                    help='JSON {head: {field: value}}, e.g. \'{"lie": {"width": 128}}\'')
    ap.add_argument("--batch-sizes", nargs="+", type=int, default=[1, 8])
    ap.add_argument("--num-steps", nargs="+", type=int, default=[10, 50])
    ap.add_argument("--image-size", type=int, default=224)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--threads", type=int, default=None, help="torch intra-op threads (CPU)")
    ap.add_argument("--compare-reference", action="store_true",
                    help="also time the heads with a fused sampler step (lie, so3xr3) on the reference path")
    ap.add_argument("--heads-only", action="store_true",
                    help="time only head.predict on cached features (no backbone / end-to-end chunk timings)")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    unknown = sorted(set(args.heads) - set(HEADS))
    if unknown:
        raise SystemExit(f"--heads: unknown {unknown}; expected some of {sorted(HEADS)}")
    device = torch.device(args.device)
    report = {
        "benchmark": "bench_heads",
        "device": torch.cuda.get_device_name(device) if device.type == "cuda" else platform.processor() or "cpu",
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "repeats": args.repeats,
        "image_size": args.image_size,
        "backbones": [
            bench_backbone(name, args.heads, args.head_overrides, args.batch_sizes, args.num_steps,
                           args.image_size, args.repeats, args.warmup, device, args.heads_only,
                           args.compare_reference)
            for name in args.backbones
        ],
    }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
