"""Aggregate per-run measurements over seeds and write ``results/`` (JSON, Markdown, PNG) and the docs page.

Every comparison between heads carries its spread over training seeds and says whether the
difference is larger than that spread; nothing here decides a winner on a single seed.
"""

from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path

import numpy as np

from vla_lie_head.analysis.metrics import compare_over_seeds, mean_and_spread

from .plan import ExperimentPlan
from .report_text import analysis_paragraphs

PAIRS = (("lie", "euclidean"), ("euclidean", "l1"), ("lie", "l1"))
SCALARS = {  # name -> (path in a run's JSON, lower is better?)
    "rotation error (deg)": (("action_error", "rotation_error_deg_mean"), True),
    "translation error (units)": (("action_error", "translation_error_mean"), True),
    "gripper accuracy": (("action_error", "gripper_accuracy_mean"), False),
    "near neither mode (bimodal)": (("mode_coverage", "near_neither"), True),
    "scenes with both modes": (("mode_coverage", "near_both_fraction_of_scenes"), False),
}


def _get(d: dict, path: tuple[str, ...]):
    for p in path:
        if not isinstance(d, dict) or p not in d:
            return None
        d = d[p]
    return d


def aggregate(measured: dict[str, dict], heads: list[str]) -> dict:
    by_head = {h: [m for m in measured.values() if m["head"] == h] for h in heads}
    agg: dict = {"heads": {}, "comparisons": {}}
    for h, runs in by_head.items():
        if not runs:
            continue
        entry: dict = {"seeds": sorted(r["seed"] for r in runs)}
        cov = [r["mode_coverage"] for r in runs if "mode_coverage" in r]
        if cov:
            entry["num_scenes"] = cov[0].get("num_scenes")
        for name, (path, _) in SCALARS.items():
            vals = [v for v in (_get(r, path) for r in runs) if v is not None]
            if vals:
                entry[name] = {**mean_and_spread(vals), "values": vals}
        for key in ("rotation_error_deg", "translation_error"):
            curves = np.array([r["action_error"][key] for r in runs])
            entry[f"{key}_per_step"] = {"mean": curves.mean(0).tolist(), "std": curves.std(0, ddof=1).tolist()
                                        if len(runs) > 1 else [0.0] * curves.shape[1]}
        jit = [r["lookahead_jitter_deg"] for r in runs if r.get("lookahead_jitter_deg")]
        if jit:
            arr = np.array(jit)
            entry["lookahead_jitter_deg"] = {"mean": arr.mean(0).tolist(),
                                             "std": arr.std(0, ddof=1).tolist() if len(jit) > 1 else [0.0] * arr.shape[1]}
        entry["manifold"] = {k: max(_get(r, ("manifold", "output", k)) for r in runs)
                             for k in ("orthogonality_error_max", "determinant_error_max")}
        ce = [r["manifold"]["clean_estimates"] for r in runs if "clean_estimates" in r.get("manifold", {})]
        if ce:
            entry["manifold_clean_estimates"] = {k: max(c[k] for c in ce)
                                                 for k in ("orthogonality_error_max", "determinant_error_max")}
        sweeps = {}
        for r in runs:
            for row in r["cost"]["k_sweep"]:
                sweeps.setdefault(str(row["num_steps"]), []).append(row)
        entry["k_sweep"] = [{"num_steps": None if k == "None" else int(k),
                             **{f: mean_and_spread([row[f] for row in rows]) for f in
                                ("chunk_latency_ms", "rotation_error_deg", "translation_error")}}
                            for k, rows in sweeps.items()]
        entry["backbone_latency_ms"] = mean_and_spread([r["cost"]["backbone_latency_ms"] for r in runs])
        rates = [r["training"]["train_samples_per_s"] for r in runs if r["training"].get("train_samples_per_s")]
        if rates:
            entry["train_samples_per_s"] = mean_and_spread(rates)
        entry["num_parameters_head"] = runs[0]["cost"]["num_parameters_head"]
        agg["heads"][h] = entry
    for a, b in PAIRS:
        if a not in agg["heads"] or b not in agg["heads"]:
            continue
        for name, (path, lower) in SCALARS.items():
            if name in agg["heads"][a] and name in agg["heads"][b]:
                cmp = compare_over_seeds(agg["heads"][a][name]["values"], agg["heads"][b][name]["values"])
                better = (cmp["difference"] < 0) == lower
                cmp["better"] = a if (better and cmp["larger_than_spread"]) else (
                    b if cmp["larger_than_spread"] else "neither")
                agg["comparisons"].setdefault(f"{a} vs {b}", {})[name] = cmp
    return agg


def _fmt(s: dict | None, digits: int = 3) -> str:
    if not s:
        return "n/a"
    return f"{s['mean']:.{digits}f} ± {s['std']:.{digits}f}"


def _tables(agg: dict) -> str:
    heads = list(agg["heads"])
    lines = ["| metric | " + " | ".join(heads) + " |", "|---|" + "---|" * len(heads)]
    for name in SCALARS:
        lines.append(f"| {name} | " + " | ".join(_fmt(agg["heads"][h].get(name)) for h in heads) + " |")
    lines.append("| head parameters | " + " | ".join(f"{agg['heads'][h]['num_parameters_head']:,}" for h in heads) + " |")
    lines.append("| backbone latency (ms, batch 1) | " + " | ".join(_fmt(agg['heads'][h]['backbone_latency_ms'], 1)
                                                            for h in heads) + " |")
    lines.append("| training samples/s | " + " | ".join(_fmt(agg['heads'][h].get('train_samples_per_s'), 1)
                                                     for h in heads) + " |")
    lines += ["", "Mean ± standard deviation over training seeds (seeds: "
              + ", ".join(f"{h} {agg['heads'][h]['seeds']}" for h in heads) + ").", "",
              "| comparison | metric | difference (a - b) | Welch t | verdict |", "|---|---|---|---|---|"]
    for pair, rows in agg["comparisons"].items():
        for name, c in rows.items():
            lines.append(f"| {pair} | {name} | {c['difference']:+.4f} | {c['welch_t']:.2f} | {c['verdict']}"
                         + (f"; better: {c['better']}" if c["better"] != "neither" else "") + " |")
    lines += ["", "| head | K | chunk latency (ms) | rotation error (deg) | translation error |", "|---|---|---|---|---|"]
    for h in heads:
        for row in agg["heads"][h]["k_sweep"]:
            lines.append(f"| {h} | {row['num_steps'] or '-'} | {_fmt(row['chunk_latency_ms'], 1)} | "
                         f"{_fmt(row['rotation_error_deg'], 2)} | {_fmt(row['translation_error'])} |")
    lines += ["", "| head | max orthogonality error, outputs | max det error, outputs | "
                  "max orthogonality error, clean estimates | max det error, clean estimates |", "|---|---|---|---|---|"]
    for h in heads:
        m, c = agg["heads"][h]["manifold"], agg["heads"][h].get("manifold_clean_estimates", {})
        lines.append(f"| {h} | {m['orthogonality_error_max']:.2e} | {m['determinant_error_max']:.2e} | "
                     f"{c.get('orthogonality_error_max', float('nan')):.2e} | {c.get('determinant_error_max', float('nan')):.2e} |")
    return "\n".join(lines)


def _frame_table(frame: dict | None) -> str:
    if not frame:
        return "(not measured)"
    lines = ["| sigma | lie: left-translation error (max) | euclidean: left-translation error (mean) | "
             "lie: world-frame Ad form (max) | conjugation, both (max) |", "|---|---|---|---|---|"]
    for lie, euc in zip(frame["lie"], frame["euclidean"]):
        lines.append(f"| {lie['sigma']} | {lie['left_translation_error_max']:.1e} | "
                     f"{euc['left_translation_error_mean']:.3f} | {lie['world_frame_noise_error_max']:.1e} | "
                     f"{max(lie['conjugation_error_max'], euc['conjugation_error_max']):.1e} |")
    return "\n".join(lines)


COLORS = {"l1": "#7f7f7f", "euclidean": "#d62728", "lie": "#17becf"}


def _plots(agg: dict, frame: dict | None, out: Path) -> None:
    """One PNG per analysis (the frame-covariance plot only when it was measured)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figures = [("action_error_per_step", _plot_action_error, (10, 3.6)), ("lookahead_jitter", _plot_jitter, None),
               ("speed_quality", _plot_speed_quality, None), ("mode_coverage", _plot_mode_coverage, None)]
    for name, draw, size in figures:
        fig = plt.figure(figsize=size or (5.5, 3.6))
        draw(fig, agg)
        _save(fig, out / f"{name}.png")
    if frame:
        fig = plt.figure(figsize=(5.5, 3.6))
        _plot_frame(fig, frame)
        _save(fig, out / "frame_covariance.png")


def _save(fig, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _plot_action_error(fig, agg: dict) -> None:
    axes = fig.subplots(1, 2)
    for h, e in agg["heads"].items():
        for ax, key, label in ((axes[0], "rotation_error_deg_per_step", "rotation error (deg)"),
                               (axes[1], "translation_error_per_step", "translation error (controller units)")):
            m, s = np.array(e[key]["mean"]), np.array(e[key]["std"])
            x = np.arange(1, len(m) + 1)
            ax.plot(x, m, marker="o", color=COLORS.get(h), label=h)
            ax.fill_between(x, m - s, m + s, color=COLORS.get(h), alpha=0.2)
            ax.set_xlabel("chunk step")
            ax.set_ylabel(label)
    axes[0].legend()
    fig.suptitle("Action error per chunk step (held-out split, mean ± std over seeds)")


def _plot_jitter(fig, agg: dict) -> None:
    ax = fig.subplots()
    for h, e in agg["heads"].items():
        if "lookahead_jitter_deg" in e:
            m, s = np.array(e["lookahead_jitter_deg"]["mean"]), np.array(e["lookahead_jitter_deg"]["std"])
            x = np.arange(1, len(m) + 1)
            ax.errorbar(x, m, yerr=s, marker="o", capsize=3, color=COLORS.get(h), label=h)
    ax.set_xlabel("denoising step")
    ax.set_ylabel("consecutive clean estimates (deg)")
    ax.set_yscale("log")
    ax.legend()
    ax.set_title("Look-ahead stability (geodesic jitter)")


def _plot_speed_quality(fig, agg: dict) -> None:
    ax = fig.subplots()
    for h, e in agg["heads"].items():
        rows = e["k_sweep"]
        xs = [r["chunk_latency_ms"]["mean"] for r in rows]
        ys = [r["rotation_error_deg"]["mean"] for r in rows]
        es = [r["rotation_error_deg"]["std"] for r in rows]
        ax.errorbar(xs, ys, yerr=es, marker="o", capsize=3, color=COLORS.get(h), label=h)
        for r, x, y in zip(rows, xs, ys):
            if r["num_steps"]:
                ax.annotate(f"K={r['num_steps']}", (x, y), fontsize=7, xytext=(3, 3), textcoords="offset points")
    ax.set_xlabel("chunk latency, batch 1 (ms)")
    ax.set_ylabel("rotation error (deg)")
    ax.legend()
    ax.set_title("Speed / quality over denoising steps K")


def _plot_mode_coverage(fig, agg: dict) -> None:
    ax = fig.subplots()
    heads = [h for h in agg["heads"] if "near neither mode (bimodal)" in agg["heads"][h]]
    for i, h in enumerate(heads):
        e = agg["heads"][h]
        ax.bar(i - 0.2, e["scenes with both modes"]["mean"], 0.4, yerr=e["scenes with both modes"]["std"],
               color=COLORS.get(h), capsize=3)
        ax.bar(i + 0.2, e["near neither mode (bimodal)"]["mean"], 0.4, yerr=e["near neither mode (bimodal)"]["std"],
               color=COLORS.get(h), alpha=0.45, hatch="//", capsize=3)
    ax.set_xticks(range(len(heads)), heads)
    ax.set_ylabel("fraction")
    ax.set_title("Bimodal scenes: solid = scenes with both modes sampled,\nhatched = samples near neither mode",
                 fontsize=9)


def _plot_frame(fig, frame: dict) -> None:
    ax = fig.subplots()
    for name in ("lie", "euclidean"):
        xs = [r["sigma"] for r in frame[name]]
        ys = [max(r["left_translation_error_mean"], 1e-17) for r in frame[name]]
        ax.plot(xs, ys, marker="o", color=COLORS[name], label=name)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xticks(xs, [f"{x:g}" for x in xs])
    ax.minorticks_off()
    ax.set_xlabel("noise level sigma")
    ax.set_ylabel("geodesic error of the frame identity")
    ax.set_title("Frame covariance of noising (change of world frame)")
    ax.legend()


def _paragraphs(agg: dict, frame: dict | None) -> str:
    """One paragraph per analysis; the data-dependent sentences are computed, the caveats fixed."""
    return analysis_paragraphs(agg, frame)


def write_report(plan: ExperimentPlan, training: list[dict], measured: dict, frame: dict | None,
                 machine: dict, wall_seconds: float, progress=print) -> Path:
    out = plan.output_dir
    out.mkdir(parents=True, exist_ok=True)
    agg = aggregate(measured, plan.config.heads)
    command = " ".join(["python scripts/run_experiment.py", *map(shlex.quote, sys.argv[1:])])  # as it ran
    doc = {"command": command, "argv": sys.argv, "machine": machine, "wall_seconds": wall_seconds,
           "training": training, "aggregate": agg, "frame_covariance": frame, "runs": measured}
    (out / "experiment.json").write_text(json.dumps(doc, indent=1))
    tables = _tables(agg) if agg["heads"] else "(no trained policy)"
    summary = f"# Experiment summary\n\n`{command}` — {wall_seconds / 60:.1f} min on {machine['cpu_count']} CPUs\n\n" \
              f"{tables}\n\n## Frame covariance\n\n{_frame_table(frame)}\n"
    (out / "summary.md").write_text(summary)
    if agg["heads"]:
        _plots(agg, frame, out)
    failed = [t for t in training if not t["status"].startswith(("ok", "done"))]
    if plan.config.docs_path and not plan.quick:
        docs = Path(plan.config.docs_path)
        docs.parent.mkdir(parents=True, exist_ok=True)
        rel = Path("..") / out  # docs/ -> results/
        body = [
            "# Results: three action heads on the synthetic SE(3) study (CPU)",
            "",
            f"Generated by `python scripts/run_experiment.py` from `{out / 'experiment.json'}`; do not edit by hand.",
            "",
            f"* Command: `{command}`",
            f"* Machine: {machine['processor']}, {machine['cpu_count']} CPUs, {machine['platform']}, "
            f"Python {machine['python']}, torch {machine['torch']}; no GPU",
            f"* Wall time: {wall_seconds / 60:.1f} min; training runs: "
            + ", ".join(f"{t['name']} {t['status']}" for t in training),
            "* Data: the synthetic SE(3) demo dataset (procedural images, screw-motion demos, some bimodal scenes) "
            "and a held-out split generated with another seed. **This is not LIBERO**: it checks that the heads, "
            "the geometry and the protocol behave as the maths says, not which head wins on robots.",
            "",
            "## Tables",
            "",
            tables,
            "",
            "## Frame covariance",
            "",
            _frame_table(frame),
            "",
            "## Plots",
            "",
            *[f"![{n}]({rel / n}.png)" for n in ("action_error_per_step", "lookahead_jitter", "speed_quality",
                                                  "mode_coverage", "frame_covariance")],
            "",
            "## What the numbers show, and what they do not",
            "",
            _paragraphs(agg, frame),
        ]
        if failed:
            body += ["", "**Failed runs:** " + ", ".join(f"{t['name']}: {t['status']}" for t in failed)]
        docs.write_text("\n".join(body) + "\n")
        progress(f"wrote {docs}")
    progress(f"wrote {out}/ (experiment.json, summary.md, plots) in {wall_seconds / 60:.1f} min")
    return out
