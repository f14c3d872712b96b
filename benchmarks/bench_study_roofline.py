#!/usr/bin/env python
"""How far the study's training step is from this core's matmul speed: the ceiling on any kernel-level speed-up.

  python benchmarks/bench_study_roofline.py          # writes results/bench/study_roofline.json

Why: issue 20 asks for >= 2x study runs per CPU-hour, and the ensemble step (``study/ensemble.py``) is most
of a run's CPU time (``results/bench/study_throughput*.json``: ``step`` is 80-85% of ``total``). If the step
already runs near the speed at which this core multiplies matrices, no fusion, compilation or batching can
make it much cheaper; only less arithmetic per run can. So, per (task, head) and in this one process:

* ``flop_per_step``: the floating-point operations of one ensemble step (5 seeds, forward + backward +
  AdamW), counted by ``torch.utils.flop_counter.FlopCounterMode`` (matmuls and attention; elementwise ops
  are not counted, so the achieved rate below is a lower bound on the work done);
* ``ms_per_step``: CPU milliseconds of the same step (median of ``--repeats`` blocks, one torch thread);
* ``gemm_gflops``: this core's rate on the step's own matmul shapes (the denoiser's widest layer, batched
  as vmap batches it), and ``peak_gflops`` on a large square matmul, measured between the steps;
* ``ceiling``: ``ms_per_step`` over the time the counted FLOPs would take at ``peak_gflops``: the most a
  perfect kernel for the counted work could gain on the step (an upper bound; real kernels on these small
  shapes run at ``gemm_gflops``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch  # noqa: E402
from torch.utils.flop_counter import FlopCounterMode  # noqa: E402

from vla_lie_head.study import ensemble as ens  # noqa: E402
from vla_lie_head.study.config import load_study_config  # noqa: E402
from vla_lie_head.study.runner import effective_configs, head_settings  # noqa: E402
from vla_lie_head.study.train import _lr_factor  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PAIRS = ["chunk:lie", "chunk:rotmat9", "keypose:lie", "delta:lie", "chunk:l1"]


def gemm_rate(batch: int, m: int, k: int, n: int, repeats: int = 20) -> float:
    """GFLOP/s of ``(batch, m, k) @ (batch, k, n)`` (CPU time, one thread)."""
    a, b = torch.randn(batch, m, k), torch.randn(batch, k, n)
    for _ in range(3):
        torch.bmm(a, b)
    t = time.process_time()
    for _ in range(repeats):
        torch.bmm(a, b)
    return 2.0 * batch * m * k * n * repeats / (time.process_time() - t) / 1e9


def measure_pair(pair: str, repeats: int, block: int) -> dict:
    task_name, head = pair.split(":")
    cfg = load_study_config(ROOT / "configs/study.yaml")
    train, _, seeds, _ = effective_configs(cfg, False)
    task = cfg.task_configs.build(task_name)
    settings = head_settings(cfg, task_name)
    members = [ens.build_member(task, head, s, train, settings) for s in seeds]
    mode = ens.pick_mode(task, head, train)
    step = {"loop": ens._LoopStep, "vmap": ens._VmapStep}[mode](members, train, True)
    lr = train.lr * _lr_factor(1, train)
    batches = ens._draw_batches(task, members, train.batch_size)
    for _ in range(3):
        step(batches, lr, train)
    counter = FlopCounterMode(display=False)
    with counter:
        step(batches, lr, train)
    flops = counter.get_total_flops()
    times = []
    for _ in range(repeats):
        t = time.process_time()
        for _ in range(block):
            step(batches, lr, train)
        times.append((time.process_time() - t) / block)
    sec = statistics.median(times)
    score = settings.get("score") or {}
    width = int(score.get("width", 64)) if head != "l1" else int((settings.get("l1") or {}).get("hidden_dim", 128))
    tokens = train.batch_size * task.chunk_size
    shape_rate = gemm_rate(len(seeds), tokens, width, 4 * width)
    peak = gemm_rate(1, 1024, 1024, 1024, repeats=5)
    achieved = flops / sec / 1e9
    return {"pair": pair, "mode": mode, "members": len(seeds), "tokens_per_member": tokens,
            "flop_per_step": flops, "ms_per_step": round(1e3 * sec, 2), "achieved_gflops": round(achieved, 2),
            "gemm_gflops": round(shape_rate, 2), "peak_gflops": round(peak, 2),
            "fraction_of_gemm": round(achieved / shape_rate, 3), "fraction_of_peak": round(achieved / peak, 3),
            "ceiling": round(peak / achieved, 2), "ceiling_at_gemm_rate": round(shape_rate / achieved, 2)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pairs", nargs="+", default=PAIRS, help="task:head")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--block", type=int, default=10, help="steps per timed block")
    ap.add_argument("--out", default=str(ROOT / "results/bench/study_roofline.json"))
    args = ap.parse_args()
    torch.set_num_threads(1)
    rows = []
    for pair in args.pairs:
        row = measure_pair(pair, args.repeats, args.block)
        row["loadavg"] = [float(x) for x in Path("/proc/loadavg").read_text().split()[:3]]
        rows.append(row)
        print(json.dumps(row), flush=True)
    out = {"benchmark": "study_roofline", "torch": torch.__version__, "python": platform.python_version(),
           "threads": torch.get_num_threads(), "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
           "pairs": rows, "command": "python benchmarks/bench_study_roofline.py " + " ".join(sys.argv[1:])}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
