"""Does a trained policy's sampler choose between modes at one state? Independently seeded chunks at the first
state of training demos, their direction in the table plane, split into two clusters.

Why: a closed-loop episode asks the policy for a chunk every 8 steps. A sampler faithful to multimodal demos
(which object first) answers with either mode at the start; drawn afresh at every chunk it can switch mode
mid-episode, which no demonstration does. This measures the split; the harness's ``noise_seeding`` option is the
protocol-side answer. A deterministic head (l1) has a minority share of 0.

    python -m vla_lie_head.experiment.chunk_modes runs/libero_closed_loop_v2/t0-euclidean-seed0 --states 5

``--errors`` adds each action dimension's signed and absolute error of one seeded chunk per held-out sample (the
run's validation demos): the demos are top-down, so roll / pitch errors are tilt the policy adds, which a closed
loop integrates step after step.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np


def two_direction_split(angles_deg: np.ndarray, min_separation_deg: float = 30.0, iters: int = 20
                        ) -> dict[str, float]:
    """Two-means on the unit circle: the two centres (degrees) and the share of samples in the smaller cluster
    (0 when the centres are less than ``min_separation_deg`` apart: one direction's spread, not two modes)."""
    u = np.stack([np.cos(np.radians(angles_deg)), np.sin(np.radians(angles_deg))], axis=1)
    far = int(np.argmin(u @ u[0]))  # start from the first sample and the one farthest from it
    centres = np.stack([u[0], u[far]])
    labels = np.zeros(len(u), dtype=int)
    for _ in range(iters):
        labels = np.argmax(u @ centres.T, axis=1)
        for k in range(2):
            if (labels == k).any():
                m = u[labels == k].mean(axis=0)
                centres[k] = m / max(np.linalg.norm(m), 1e-12)
    counts = np.bincount(labels, minlength=2)
    gap = float(np.degrees(np.arccos(np.clip(centres[0] @ centres[1], -1.0, 1.0))))
    minority = float(counts.min() / counts.sum()) if gap >= min_separation_deg else 0.0
    angles = np.degrees(np.arctan2(centres[:, 1], centres[:, 0]))
    return {"centre_a_deg": float(angles[0]), "centre_b_deg": float(angles[1]), "separation_deg": gap,
            "minority_share": minority}


def first_state_splits(parts: tuple, states: int = 5, samples: int = 32) -> list[dict[str, Any]]:
    """For the first ``states`` training demos of a closed-loop run: the split of ``samples`` seeded chunks'
    summed xy displacement (the policy's raw actions, the run's own data and statistics); ``parts`` from
    :func:`load_run`."""
    import torch

    train_ds, _, policy = parts
    firsts = np.flatnonzero(train_ds._t == 0)[:states]  # each demo's first sample, without reading any
    out = []
    with torch.inference_mode():
        for i in firsts:
            sample = train_ds[int(i)]
            proprio = np.repeat(sample["proprio"].numpy()[None].astype(np.float32), samples, axis=0)
            chunks = policy.predict_chunk(None, proprio, [sample["instruction"]] * samples,
                                          seeds=list(range(samples))).numpy()
            xy = chunks[:, :, :2].sum(axis=1)
            split = two_direction_split(np.degrees(np.arctan2(xy[:, 1], xy[:, 0])))
            demo_xy = sample["actions"].numpy()[:, :2].sum(axis=0)
            out.append({"demo": sample["demo"], "demo_direction_deg": float(np.degrees(np.arctan2(demo_xy[1], demo_xy[0]))),
                        **split})
    return out


def load_run(run_dir: str | Path) -> tuple:
    """(train dataset, validation dataset, policy) of a closed-loop run: built once, read by both measurements."""
    import yaml

    from libero_eval.policies import load_policy
    from vla_lie_head.training.config import TrainConfig
    from vla_lie_head.training.data_setup import build_datasets
    from vla_lie_head.utils.config import from_dict

    run = Path(run_dir)
    cfg = from_dict(TrainConfig, yaml.safe_load((run / "train_config.yaml").read_text()))
    train_ds, val_ds, _ = build_datasets(cfg, say=lambda _msg: None)
    return train_ds, val_ds, load_policy(str(run / "policy")).policy


def held_out_errors(parts: tuple, samples: int = 256) -> dict[str, list[float]]:
    """Per action dimension (x y z roll pitch yaw, raw units), the mean signed and mean absolute error of one
    seeded chunk against the demo's, over ``samples`` evenly spaced validation samples."""
    import torch

    _, val_ds, policy = parts
    picks = [val_ds[i] for i in range(0, len(val_ds), max(1, len(val_ds) // samples))][:samples]
    proprio = np.stack([s["proprio"].numpy() for s in picks]).astype(np.float32)
    truth = np.stack([s["actions"].numpy() for s in picks])
    with torch.inference_mode():
        pred = policy.predict_chunk(None, proprio, [picks[0]["instruction"]] * len(picks),
                                    seeds=list(range(len(picks)))).numpy()
    err = pred[:, :, :6] - truth[:, :, :6]
    return {"dims": ["x", "y", "z", "roll", "pitch", "yaw"], "samples": len(picks),
            "mean_signed": err.mean(axis=(0, 1)).tolist(), "mean_abs": np.abs(err).mean(axis=(0, 1)).tolist()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run_dir")
    parser.add_argument("--states", type=int, default=5)
    parser.add_argument("--samples", type=int, default=32)
    parser.add_argument("--errors", action="store_true", help="also the held-out per-dimension action errors")
    args = parser.parse_args()
    parts = load_run(args.run_dir)
    rows = first_state_splits(parts, args.states, args.samples)
    out = {"run": args.run_dir, "samples": args.samples, "states": rows,
           "mean_minority_share": float(np.mean([r["minority_share"] for r in rows]))}
    if args.errors:
        out["held_out_errors"] = held_out_errors(parts)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
