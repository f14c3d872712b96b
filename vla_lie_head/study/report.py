"""Write the study's results: ``<output_dir>/study.json``, per-task tables, plots and ``docs/results.md``."""

from __future__ import annotations

import json
import math
import os
import platform
from pathlib import Path

import torch

from vla_lie_head.utils.config import to_dict

from .analysis import primary_analysis
from .config import StudyConfig
from .report_plots import plot_curves, plot_jitter, plot_task
from .report_text import render_markdown
from .stats import compare_heads, mean_std

PLATEAU_TOLERANCE = 0.03  # |validation change over the last quarter| at or below this: the run plateaued
ABLATION_METRICS = ("energy_distance", "mode_weight_error", "precision", "coverage", "plateau_change")

STOCHASTIC = ("energy_distance", "mode_weight_error", "precision", "coverage")
VERDICT_METRICS = ("energy_distance", "mode_weight_error", "precision", "coverage", "l1_risk",
                   "rotation_error_deg", "translation_error_m", "cost_ms_per_chunk", "success_rate") + tuple(
                       f"stoch_{m}" for m in STOCHASTIC)
GEOMETRY_METRICS = ("energy_distance", "mode_weight_error", "precision", "coverage", "success_rate",
                    "stoch_energy_distance")
TABLE_METRICS = VERDICT_METRICS + ("orthogonality_before_max", "orthogonality_after_max", "jitter_last_raw",
                                   "jitter_last_after", "plateau_change")


def plateau_change(curve: list[dict], key: str = "val_energy") -> float:
    """Relative change of a validation curve's ``key`` over the last quarter of training (plateau: ~0); the
    study's rule, also read by the closed loop's training table."""
    vals = [c[key] for c in curve]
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
        for k, v in m.pop("probe", {}).items():  # delta's linear probe of the conditioning
            m[f"probe_{k}"] = v
        if m.get("jitter_after_deg"):
            m["jitter_last_after"], m["jitter_last_raw"] = m["jitter_after_deg"][-1], m["jitter_before_deg"][-1]
        runs.setdefault(r["task"], {}).setdefault(r["head"], []).append(r)
    return runs


def _floor_gaps(table: dict, floors: dict) -> None:
    """Each head's gap to its own floor on the energy distance (in place: ``table[h]['gap_to_floor']``)."""
    for h, row in table.items():
        f = floors.get(h, {}).get("energy_distance")
        if f is not None and "energy_distance" in row:
            row["gap_to_floor"] = (row["energy_distance"][0] - f, row["energy_distance"][1])


def plateau_summary(results: list[dict]) -> dict:
    """Per run, the relative validation change over the last quarter; which runs exceed the tolerance."""
    per_run = {f"{r['task']}/{r['head']}{'-' + r['variant'] if r.get('variant') else ''}-seed{r['seed']}":
               plateau_change(r["curve"]) for r in results}
    over = {k: v for k, v in per_run.items() if math.isfinite(v) and abs(v) > PLATEAU_TOLERANCE}
    unmeasured = sorted(k for k, v in per_run.items() if not math.isfinite(v))
    return {"tolerance": PLATEAU_TOLERANCE, "per_run": per_run, "not_plateaued": over, "unmeasured": unmeasured}


def ablation_table(cfg: StudyConfig, main_runs: dict, ablation_runs: dict, seeds: list[int]) -> dict:
    """``[task][head][variant] -> {metric: (mean, std), 'seeds': [...]}``; the study's own variant from its runs."""
    ab = cfg.ablation
    if ab is None:
        return {}
    out: dict = {}
    for task in [t for t in ab.tasks if t in cfg.tasks]:
        for head in [h for h in ab.heads if h in cfg.heads]:
            for variant in ab.variants:
                if head not in ab.variant_heads.get(variant, ab.heads):
                    continue
                if variant == ab.same_as_study:
                    rs = [r for r in main_runs.get(task, {}).get(head, []) if r["seed"] in seeds]
                else:
                    rs = [r for r in ablation_runs.get(task, {}).get(head, []) if r.get("variant") == variant]
                if not rs:
                    continue
                row = {m: mean_std([r["metrics"][m] for r in rs]) for m in ABLATION_METRICS if m in rs[0]["metrics"]}
                row["seeds"] = sorted(r["seed"] for r in rs)
                out.setdefault(task, {}).setdefault(head, {})[variant] = row
    return out


def summarize(cfg: StudyConfig, results: list[dict], truth: dict, ablation_seeds: list[int] | None = None) -> dict:
    main = [r for r in results if not r.get("variant")]
    runs = _group(main)
    ablation_runs = _group([r for r in results if r.get("variant")])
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
        _floor_gaps(table, truth.get(task, {}).get("floors", {}))
        probes = {h: {k: mean_std([r["metrics"][k] for r in rs]) for k in rs[0]["metrics"] if k.startswith("probe_")}
                  for h, rs in runs.get(task, {}).items() if any(k.startswith("probe_") for k in rs[0]["metrics"])}
        verdicts = {m: compare_heads(per_metric[m], m, cfg.alpha) for m in VERDICT_METRICS if per_metric[m]}
        # the project's question: which geometry, among the score heads alone (l1 is no sampler)
        geometry = {m: compare_heads({h: v for h, v in per_metric[m].items() if h != "l1"}, m, cfg.alpha)
                    for m in GEOMETRY_METRICS if len([h for h in per_metric.get(m, {}) if h != "l1"]) > 1}
        seeds = {h: sorted(r["seed"] for r in runs.get(task, {}).get(h, [])) for h in heads}
        out["tasks"][task] = {"table": table, "verdicts": verdicts, "geometry_verdicts": geometry,
                              "truth": truth.get(task, {}), "probe": probes,
                              "per_seed": per_metric, "seeds": seeds}
    per_seed = {t: out["tasks"][t]["per_seed"] for t in cfg.tasks}
    out["primary"] = primary_analysis(to_dict(cfg.analysis), cfg.tasks, runs, per_seed, cfg.alpha)
    out["ablation"] = ablation_table(cfg, runs, ablation_runs, ablation_seeds or [])
    out["plateau"] = plateau_summary(results)
    return {"heads": heads, **out, "runs": runs}


def write_study_report(cfg: StudyConfig, quick: bool, results: list[dict], truth: dict, notes: list[str],
                       wall_s: float, progress=print, ablation_seeds: list[int] | None = None) -> Path:

    out_dir = Path(cfg.output_dir) / ("quick" if quick else "")
    out_dir.mkdir(parents=True, exist_ok=True)
    summary = summarize(cfg, results, truth, ablation_seeds)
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
    previous = out_dir / "study.json"
    if cfg.report_only and previous.is_file():  # a rewrite ran nothing: keep what the run that did recorded
        try:
            stored = json.loads(previous.read_text())
            wall_s, machine = stored.get("wall_seconds", wall_s), stored.get("machine", machine)
            stored_report_only = bool(stored.get("config", {}).get("report_only", True))
        except (OSError, json.JSONDecodeError):
            stored_report_only = True
    else:
        stored_report_only = cfg.report_only
    config = to_dict(cfg)
    config["report_only"] = stored_report_only  # so an unchanged rewrite is byte-identical to what it rewrites
    payload = {"config": config, "quick": quick, "wall_seconds": wall_s, "machine": machine,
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
