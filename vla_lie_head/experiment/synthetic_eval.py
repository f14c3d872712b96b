"""Measure one trained policy on the held-out synthetic split: every analysis of the experiment.

The held-out split is a synthetic dataset generated with another seed (new scenes, never trained on).
Predictions use the same path as training's validation and the evaluation (``VLAPolicy.predict_batch``
-> ``predict_chunk`` on the dataset's processed images), with per-sample noise seeds so that all heads see the
same samples with the same noise.
"""

from __future__ import annotations

import json
import math
import statistics
import time
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
import torch

from vla_lie_head.analysis.metrics import chunk_action_error, lookahead_jitter, manifold_validity, mode_coverage
from vla_lie_head.data import LiberoDataConfig, LiberoDataset, collate_batch, find_hdf5_files, scan_files
from vla_lie_head.data.noops import keep_mask
from vla_lie_head.data.synthetic import MANIFEST, SyntheticConfig, ensure_demo_dataset
from vla_lie_head.geometry import se3_compose, se3_inverse, se3_log
from vla_lie_head.geometry.quaternion import quaternion_to_matrix, xyzw_to_wxyz
from vla_lie_head.policy import VLAPolicy

from .config import SyntheticStudyConfig


def ensure_test_dataset(syn: SyntheticStudyConfig, train_data_dir: str | Path) -> Path:
    """The held-out split: the training data's generator settings with another seed."""
    train_manifest = Path(train_data_dir) / MANIFEST
    base = json.loads(train_manifest.read_text())["config"] if train_manifest.is_file() else {}
    overrides = {k: v for k, v in base.items()
                 if k in ("image_size", "layout", "close_steps", "lift_steps", "target_jitter", "scene_seed")}
    overrides.update(seed=syn.test_seed, num_demos=syn.test_num_demos)
    return ensure_demo_dataset(syn.test_dir, SyntheticConfig(**overrides))


@dataclass
class TestSet:
    dataset: LiberoDataset
    indices: list[int]
    scene_indices: list[int]        # dataset indices of t = 0 of every bimodal demo
    scene_modes: torch.Tensor       # (S, 2, H, 7): the expert chunk towards each valid target


def _pose(p7: np.ndarray) -> torch.Tensor:
    """robosuite pose (pos, quat xyzw) -> 4x4 float64."""
    p7 = torch.as_tensor(np.asarray(p7, dtype=np.float64))
    t = torch.eye(4, dtype=torch.float64)
    t[:3, :3] = quaternion_to_matrix(xyzw_to_wxyz(p7[3:7]))
    t[:3, 3] = p7[:3]
    return t


def expert_chunk(start: torch.Tensor, target: torch.Tensor, omega_max: float, v_max: float, chunk: int,
                 close_steps: int, lift_steps: int, translation_scale: float, rot_scale: float,
                 lift_height: float = 0.10, layout: str = "regenerated") -> torch.Tensor:
    """The generator's rule from ``start`` to ``target``: the SE(3) geodesic in the fewest steps within the
    task's speed limits, then close, then lift (see ``vla_lie_head.data.synthetic``); first ``chunk`` actions.
    In the regenerated layout OFT's no-op rule has removed the repeated still "close" steps, as here."""
    xi = se3_log(se3_compose(se3_inverse(start), target))
    omega, v_units = xi[:3], xi[3:] / translation_scale
    n = max(1, math.ceil(max(float(omega.norm()) / omega_max, float(v_units.norm()) / v_max) - 1e-9))
    reach = torch.cat([v_units / n, omega / n / rot_scale, torch.tensor([-1.0], dtype=torch.float64)])
    rows = [reach] * n + [torch.tensor([0, 0, 0, 0, 0, 0, 1.0], dtype=torch.float64)] * close_steps
    if lift_steps:
        lift_v = target[:3, :3].T @ torch.tensor([0, 0, lift_height / lift_steps / translation_scale],
                                                 dtype=torch.float64)
        rows += [torch.cat([lift_v, torch.tensor([0, 0, 0, 1.0], dtype=torch.float64)])] * lift_steps
    actions = torch.stack(rows)
    if layout == "regenerated":
        actions = actions[torch.from_numpy(keep_mask(actions.numpy()))]
    if actions.shape[0] < chunk:
        actions = torch.cat([actions, actions[-1:].expand(chunk - actions.shape[0], -1)])
    return actions[:chunk]


def load_test_set(test_dir: str | Path, policy: VLAPolicy, max_samples: int) -> TestSet:
    records = scan_files(find_hdf5_files(test_dir))
    cfg = LiberoDataConfig.for_policy(policy.config, data_dir=str(test_dir), val_fraction=0.0, augment=False)
    ds = LiberoDataset(records, cfg, train=False)
    n = len(ds)
    indices = sorted({int(i) for i in np.linspace(0, n - 1, num=min(max_samples, n))})
    manifest = json.loads((Path(test_dir) / MANIFEST).read_text())["config"]
    starts = np.concatenate([[0], np.cumsum([r.length for r in records])[:-1]])
    scene_idx, modes = [], []
    for rec, first in zip(records, starts):
        with h5py.File(rec.file, "r") as fh:
            attrs = dict(fh["data"][rec.demo].attrs)
        if int(attrs.get("num_valid_targets", 1)) != 2:
            continue
        start = _pose(attrs["start_pose"])
        pair = [expert_chunk(start, _pose(p), float(attrs["omega_max"]), float(attrs["v_max"]),
                             policy.config.chunk_size, int(manifest.get("close_steps", 3)),
                             int(manifest.get("lift_steps", 4)), float(attrs["translation_scale"]),
                             float(attrs["rot_scale"]), layout=rec.layout) for p in attrs["target_poses"]]
        scene_idx.append(int(first))
        modes.append(torch.stack(pair))
    scene_modes = torch.stack(modes).float() if modes else torch.zeros(0, 2, policy.config.chunk_size, 7)
    return TestSet(ds, indices, scene_idx, scene_modes)


def _batches(ds: LiberoDataset, indices: list[int], size: int):
    for i in range(0, len(indices), size):
        yield collate_batch([ds[j] for j in indices[i:i + size]])


def predict(policy: VLAPolicy, batch: dict, num_steps: int | None, seeds: list[int], trajectory: bool = False):
    """The policy's one prediction path on a test batch, with these per-sample seeds."""
    return policy.predict_batch(batch, num_steps=num_steps, seeds=seeds, return_trajectory=trajectory)


def _latency_ms(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1000.0 * statistics.median(times)


def evaluate_policy(policy: VLAPolicy, test: TestSet, syn: SyntheticStudyConfig, quick: bool = False) -> dict:
    """All per-policy numbers of the experiment (plain JSON)."""
    policy.eval()
    is_score = policy.config.head_name != "l1"
    k_default = syn.num_inference_steps if is_score else None
    preds, targets, trajs = [], [], []
    for batch in _batches(test.dataset, test.indices, 32):
        seeds = batch["index"].tolist()
        out = predict(policy, batch, k_default, seeds, trajectory=True)
        chunk, traj = out
        preds.append(chunk.cpu())
        targets.append(batch["actions"])
        trajs.append([t.cpu() for t in traj])
    pred, target = torch.cat(preds), torch.cat(targets)
    result: dict = {"head": policy.config.head_name, "num_test_samples": len(test.indices),
                    "action_error": chunk_action_error(pred, target), "manifold": {"output": manifold_validity(pred)}}
    if is_score and trajs[0]:
        steps = [torch.cat([t[k] for t in trajs]) for k in range(len(trajs[0]))]
        result["lookahead_jitter_deg"] = lookahead_jitter(steps)
        result["manifold"]["clean_estimates"] = manifold_validity(torch.stack(steps), is_twist=True)

    # mode coverage on the bimodal scenes: M sampled chunks of each scene's first observation
    if test.scene_indices:
        m = syn.num_mode_samples
        samples = []
        for idx in test.scene_indices:
            sample = test.dataset[idx]
            batch = collate_batch([sample] * m)
            chunk = predict(policy, batch, k_default, [idx * 1000 + j for j in range(m)])
            samples.append(chunk.cpu())
        cov = mode_coverage(torch.stack(samples), test.scene_modes)
        result["mode_coverage"] = {**cov.__dict__, "num_scenes": len(test.scene_indices), "samples_per_scene": m}

    # cost: chunk latency at batch 1 (backbone separately) and the speed/quality curve over K
    one = collate_batch([test.dataset[test.indices[0]]])
    dev = policy.device
    backbone_ms = _latency_ms(lambda: policy.encode(one["images"].to(dev), one["proprio"].to(dev),
                                                    one["instruction"]), syn.latency_repeats)
    sweep = []
    ks = (syn.quick_k_sweep if quick else syn.k_sweep) if is_score else [None]
    for k in ks:
        chunk_ms = _latency_ms(lambda: predict(policy, one, k, [0]), syn.latency_repeats)
        if k == k_default:
            err = result["action_error"]
        else:
            p = torch.cat([predict(policy, b, k, b["index"].tolist()).cpu()
                           for b in _batches(test.dataset, test.indices, 32)])
            err = chunk_action_error(p, target)
        sweep.append({"num_steps": k, "chunk_latency_ms": chunk_ms,
                      "rotation_error_deg": err["rotation_error_deg_mean"],
                      "translation_error": err["translation_error_mean"]})
    result["cost"] = {"backbone_latency_ms": backbone_ms, "k_sweep": sweep,
                      "num_parameters_head": sum(p.numel() for p in policy.head.parameters())}
    return result
