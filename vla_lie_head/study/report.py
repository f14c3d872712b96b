"""Write the study's results: ``<output_dir>/study.json``, per-task tables, plots and ``docs/results.md``."""

from __future__ import annotations

import json
import math
import os
import platform
from pathlib import Path

import torch

from vla_lie_head.utils.config import to_dict

from .config import StudyConfig
from .report_plots import plot_curves, plot_jitter, plot_task
from .report_text import render_markdown
from .stats import compare_heads, mean_std

STOCHASTIC = ("energy_distance", "mode_weight_error", "precision", "coverage")
VERDICT_METRICS = ("energy_distance", "mode_weight_error", "precision", "coverage", "l1_risk",
                   "rotation_error_deg", "translation_error_m", "cost_ms_per_chunk", "success_rate") + tuple(
                       f"stoch_{m}" for m in STOCHASTIC)
GEOMETRY_METRICS = ("energy_distance", "mode_weight_error", "precision", "coverage", "success_rate",
                    "stoch_energy_distance")
TABLE_METRICS = VERDICT_METRICS + ("orthogonality_before_max", "orthogonality_after_max", "jitter_last_raw",
                                   "jitter_last_after", "plateau_change")


def plateau_change(curve: list[dict]) -> float:
    """Relative change of the validation energy over the last quarter of training (plateau: ~0)."""
    vals = [c["val_energy"] for c in curve]
    if len(vals) < 4:
        return math.nan
    ref = vals[int(round(0.75 * (len(vals) - 1)))]
    return float((vals[-1] - ref) / max(abs(ref), 1e-12))


def _group(results: list[dict]) -> dict:
    runs: dict = {}
    for r in results:
        m = r["metrics"]
        m["plateau_change"] = plateau_change(r["curve"])
        for k, v in m.pop("stochastic", {}).items():  # the secondary sampler's metrics, flattened
            m[f"stoch_{k}"] = v
        if m.get("jitter_after_deg"):
            m["jitter_last_after"], m["jitter_last_raw"] = m["jitter_after_deg"][-1], m["jitter_before_deg"][-1]
        runs.setdefault(r["task"], {}).setdefault(r["head"], []).append(r)
    return runs


def summarize(cfg: StudyConfig, results: list[dict], truth: dict) -> dict:
    runs = _group(results)
    heads = [h for h in cfg.heads if any(h in runs.get(t, {}) for t in cfg.tasks)]
    out = {"tasks": {}}
    for task in cfg.tasks:
        per_metric: dict = {}
        for m in TABLE_METRICS:
            per_metric[m] = {h: [r["metrics"][m] for r in runs.get(task, {}).get(h, []) if m in r["metrics"]]
                             for h in heads}
            per_metric[m] = {h: v for h, v in per_metric[m].items() if v}
        table = {h: {m: mean_std(per_metric[m][h]) for m in TABLE_METRICS if h in per_metric[m]}
                 for h in heads if h in runs.get(task, {})}
        verdicts = {m: compare_heads(per_metric[m], m, cfg.alpha) for m in VERDICT_METRICS if per_metric[m]}
        # the project's question: which geometry, among the score heads alone (l1 is no sampler)
        geometry = {m: compare_heads({h: v for h, v in per_metric[m].items() if h != "l1"}, m, cfg.alpha)
                    for m in GEOMETRY_METRICS if len([h for h in per_metric.get(m, {}) if h != "l1"]) > 1}
        seeds = {h: sorted(r["seed"] for r in runs.get(task, {}).get(h, [])) for h in heads}
        out["tasks"][task] = {"table": table, "verdicts": verdicts, "geometry_verdicts": geometry,
                              "truth": truth.get(task, {}),
                              "per_seed": per_metric, "seeds": seeds}
    return {"heads": heads, **out, "runs": runs}


def write_study_report(cfg: StudyConfig, quick: bool, results: list[dict], truth: dict, notes: list[str],
                       wall_s: float, progress=print) -> Path:

    out_dir = Path(cfg.output_dir) / ("quick" if quick else "")
    out_dir.mkdir(parents=True, exist_ok=True)
    summary = summarize(cfg, results, truth)
    runs, heads = summary.pop("runs"), summary["heads"]
    plots = {"curves": "validation_curves.png"}
    plot_curves(runs, cfg.tasks, heads, out_dir / plots["curves"])
    for task in cfg.tasks:
        plots[task] = f"metrics_{task}.png"
        plot_task(task, summary["tasks"][task]["per_seed"], truth.get(task, {}), heads, out_dir / plots[task])
    if plot_jitter(runs, cfg.tasks, heads, out_dir / "jitter.png"):
        plots["jitter"] = "jitter.png"
    machine = {"platform": platform.platform(), "cpu_count": os.cpu_count(), "torch": torch.__version__,
               "python": platform.python_version()}
    payload = {"config": to_dict(cfg), "quick": quick, "wall_seconds": wall_s, "machine": machine,
               "notes": notes, "plots": plots, **summary,
               "train_seconds": {t: {h: mean_std([r["train_seconds"] for r in rs]) for h, rs in hs.items()}
                                 for t, hs in runs.items()},
               "job_cpu_seconds": sum(r.get("cpu_seconds", 0.0) for r in results),
               "job_wall_seconds": sum(r.get("total_seconds", 0.0) for r in results)}
    (out_dir / "study.json").write_text(json.dumps(payload, indent=1, default=float))
    md = render_markdown(payload, out_dir, docs=False)
    (out_dir / "summary.md").write_text(md)
    if cfg.docs_path and not quick:
        docs = Path(cfg.docs_path)
        docs.parent.mkdir(parents=True, exist_ok=True)
        docs.write_text(render_markdown(payload, out_dir, docs=True, docs_dir=docs.parent))
        progress(f"wrote {docs}")
    progress(f"wrote {out_dir}/study.json, summary.md and {len(plots)} plots ({wall_s / 60:.1f} min)")
    return out_dir


__all__ = ["plateau_change", "summarize", "write_study_report"]
