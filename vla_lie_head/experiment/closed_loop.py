"""Issue 23's closed loop, run on this CPU: train every task x head x seed, evaluate each in the simulator,
report, and write ``docs/results_libero.md``.

Resumable at every level: a trained policy is never trained again, the harness skips recorded episodes,
the training seconds are kept as each run ends (``<output>/training_seconds.json``). The evaluations run one
after another (each already uses ``eval_workers`` simulator processes); the training runs
``parallel_jobs`` at a time.
"""

from __future__ import annotations

import json
import os
import subprocess
import time
from pathlib import Path
from typing import Any, Callable

from vla_lie_head.utils.atomic import update_json_file
from vla_lie_head.utils.config import to_dict

from .plan import ExperimentPlan, TrainJob, closed_loop_report_command, closed_loop_report_dir, variant_suffix
from .training_curves import CURVES_FILE, METRIC, cell_curve, keep_curve, summary_of

REPO_ROOT = Path(__file__).resolve().parents[2]
SECONDS_FILE = "training_seconds.json"
EVAL_SECONDS_FILE = "evaluation_seconds.json"


def _record(path: Path, name: str, value: dict[str, Any]) -> None:
    """Add one entry to a small JSON ledger, atomically and under a lock (a crash keeps every earlier entry;
    blocks run side by side keep each other's)."""
    update_json_file(path, lambda data: {**data, name: value}, "a closed-loop cost ledger")


def run_closed_loop(plan: ExperimentPlan, progress: Callable[[str], None] = print) -> Path:
    from .runner import run_training

    ledger = plan.output_dir / SECONDS_FILE
    used = _torch_threads(plan)

    run_dirs = {j.name: j.run_dir for j in plan.train_jobs}

    def record_training(res: dict[str, Any]) -> None:
        if res["status"] != "ok":
            return
        keep_curve(plan.output_dir / CURVES_FILE, res["name"], run_dirs[res["name"]])
        entry = {"seconds": res["seconds"], "threads": used or res.get("threads")}
        # resumed from a checkpoint: the seconds are this invocation's, the interrupted part's were never recorded
        _record(ledger, res["name"], {**entry, "resumed": True} if res.get("resumed") else entry)

    run_training(plan, progress, on_result=record_training)  # recorded as each run ends
    failed = [j.name for j in plan.train_jobs if not j.done()]
    if failed:
        raise RuntimeError(f"training failed for {failed}; see their logs beside the run directories")
    eval_ledger = plan.output_dir / EVAL_SECONDS_FILE
    for ev in plan.eval_jobs:
        progress(f"{ev.name}: {' '.join(ev.command)}")
        t0 = time.perf_counter()
        subprocess.run(ev.command, check=True, cwd=REPO_ROOT)  # the harness resumes episode by episode
        key = f"{ev.name}{variant_suffix(plan.config)}"
        before = json.loads(eval_ledger.read_text()).get(key, {}) if eval_ledger.is_file() else {}
        wall = float(before.get("wall_seconds", 0.0)) + time.perf_counter() - t0
        _record(eval_ledger, key, {"wall_seconds": wall})
        # summed over invocations: a resumed evaluation adds what it ran (a re-run of a finished one, its start-up)
    if plan.grid:  # every cell evaluated so far (this block's and earlier blocks'), not only this block's
        evaluated = {name: path for name, path in plan.grid.items() if path.is_file()}
        subprocess.run(closed_loop_report_command(plan.config, evaluated, plan.output_dir), check=True, cwd=REPO_ROOT)
    if plan.config.docs_path:
        path = write_closed_loop_doc(plan)
        progress(f"wrote {path}")
    return plan.output_dir


def _torch_threads(plan: ExperimentPlan) -> int | None:
    """The threads each training run computes with: its config's ``run.num_threads`` when set (the runner's
    per-job share of the cores is then only an upper bound, and would overstate the CPU-hours)."""
    from vla_lie_head.training import build_train_config

    cl = plan.config.closed_loop
    return build_train_config(cl.train_config, head=plan.config.heads[0], overrides=list(cl.train_overrides)).run.num_threads


def missing_cells(plan: ExperimentPlan) -> list[str]:
    """The grid's cells without all their episodes: the document is the whole grid's, run block by block."""
    want = plan.config.closed_loop.trials_per_task * len(plan.config.closed_loop.eval_seeds)
    return [name for name, path in plan.grid.items() if not path.is_file() or _episode_count(path) < want]


def grid_lines(plan: ExperimentPlan, missing: list[str]) -> list[str]:
    done = len(plan.grid) - len(missing)
    lines = [f"* cells evaluated: {done} of {len(plan.grid)} (task x head x training seed)"]
    if missing:
        lines.append(f"* **not run yet** (every number below is over the evaluated cells only): {', '.join(missing)}")
    return lines


def _episode_count(path: Path) -> int:
    from libero_eval.results import latest_by_key, read_records

    return sum(1 for r in latest_by_key(read_records(path)).values() if r.get("error") is None)


def _episode_seconds(plan: ExperimentPlan) -> float:
    """Worker-seconds of every recorded episode (reset included), from the harness's records."""
    total = 0.0
    for cell_file in plan.grid.values():
        for path in sorted(cell_file.parent.glob("episodes*.jsonl")):
            for line in path.read_text().splitlines():
                if line.strip():
                    total += float(json.loads(line).get("seconds") or 0.0)
    return total


def cost_lines(plan: ExperimentPlan) -> list[str]:
    """CPU-hours per stage, measured (training: wall x threads of each run; evaluation: episode seconds)."""
    ledger = plan.output_dir / SECONDS_FILE
    runs = json.loads(ledger.read_text()) if ledger.is_file() else {}
    train_s = sum(float(v["seconds"]) * float(v.get("threads") or 1) for v in runs.values())
    eval_s = _episode_seconds(plan)
    return [f"* training: {len(runs)} runs recorded, {train_s / 3600:.2f} CPU-hours "
            f"(wall x threads per run, {plan.output_dir / SECONDS_FILE})",
            f"* evaluation: {eval_s / 3600:.2f} CPU-hours of simulator workers (sum of the episodes' seconds, reset "
            "included; the policy's own process comes on top)"]


def training_lines(plan: ExperimentPlan) -> list[str]:
    """Per trained policy: its validation action error first and last, the change over the last quarter of
    training and whether that meets the geometry study's plateau rule (``study.report.plateau_change``)."""
    from vla_lie_head.study.report import PLATEAU_TOLERANCE

    ledger = plan.output_dir / SECONDS_FILE
    seconds = json.loads(ledger.read_text()) if ledger.is_file() else {}
    rows = []
    for job, entry in cell_curves(plan):
        summary = summary_of(entry)
        if summary is None:
            continue
        change = summary["change"]
        plateau = "-" if change != change else ("yes" if abs(change) <= PLATEAU_TOLERANCE else "no")
        timing = seconds.get(job.name, {})
        wall = timing.get("seconds")
        wall_text = "-" if wall is None else f"{wall:.0f}" + (" (resumed: the last part only)" if timing.get("resumed") else "")
        rows.append(f"| {job.name} | {summary['steps']} | {summary['first']:.4f} -> "
                    f"{summary['last']:.4f} | {100 * change:+.1f}% | {plateau} | "
                    f"{wall_text} |")
    if not rows:
        return []
    return ["## Training (measured)", "",
            f"Validation action error (raw units) at the first and last validation; plateau: its change over the "
            f"last quarter of training within {100 * PLATEAU_TOLERANCE:.0f}% (the geometry study's rule, reported, "
            "not used to stop).", "",
            "| policy | steps | validation error | change over last quarter | plateau | training s |",
            "|---|---|---|---|---|---|", *rows, ""]


PLAN = ("The analysis, written before the final runs: the primary outcome is the success rate over each task's 50 "
        "official initial states; a head's rate is the mean over its training seeds and the tasks; the primary "
        "tests are the configured head pairs, each a hierarchical bootstrap over training seeds, tasks and episodes "
        "(two-sided bootstrap p), Holm-corrected together at alpha {alpha}. McNemar on single policies and "
        "everything per task is exploratory.")


def primary_lines(summary: dict[str, Any], alpha: float = 0.05, complete: bool = True,
                  exploratory: bool = False) -> list[str]:
    """The pre-registered head comparisons with Holm-adjusted p-values (from the report's seed-level rows);
    while cells of the grid are missing (``complete`` False) the rows are interim and carry no verdict. An
    ``exploratory`` grid (one added after seeing results) gets the same table under a title that says so."""
    from vla_lie_head.study.stats import holm

    rows = [r for r in summary.get("seed_level") or [] if "p_bootstrap" in r]
    lines = (["## Head comparisons (EXPLORATORY: this grid was added after seeing results; its config says why)", "",
              "The same tests as the pre-registered plan, read as exploration, not as its primary analysis.", ""]
             if exploratory else ["## Primary analysis (pre-registered)", "", PLAN.format(alpha=alpha), ""])
    if not rows:
        return lines + ["(no comparison with every trained model of both heads yet)", ""]
    adjusted = holm([r["p_bootstrap"] for r in rows])
    lines += ["| A | B | seeds | tasks | A - B (points) | 95% CI | bootstrap p | Holm p | verdict |",
              "|---|---|---|---|---|---|---|---|---|"]
    for r, p_holm in zip(rows, adjusted):
        lo, hi = r["ci"]
        verdict = "differ" if p_holm < alpha else "no evidence of a difference"
        verdict = verdict if complete else "interim (grid incomplete): no verdict"
        lines.append(f"| {r['a']} | {r['b']} | {r['seeds_a']} vs {r['seeds_b']} | {r['tasks']} | {100 * r['diff']:+.1f} | "
                     f"[{100 * lo:+.1f}, {100 * hi:+.1f}] | {r['p_bootstrap']:.3g} | {p_holm:.3g} | {verdict} |")
    return lines + [""]


HEAD_COLOURS = {"l1": "tab:gray", "euclidean": "tab:blue", "lie": "tab:red", "so3xr3": "tab:orange",
                "rotmat9": "tab:green", "rot6d": "tab:purple"}


def cell_curves(plan: ExperimentPlan) -> list[tuple[TrainJob, dict[str, Any]]]:
    """Every cell trained so far (this block's and earlier blocks'), with its validation record: from its run
    directory while that exists, else from the results' ledger (``training_curves``)."""
    out = []
    for job in plan.grid_jobs or plan.train_jobs:
        entry = cell_curve(plan.output_dir / CURVES_FILE, job.name, job.run_dir, job.done())
        if entry is not None:
            out.append((job, entry))
    return out


def _older_figures(plan: ExperimentPlan) -> list[str]:
    """Figures of cells whose curves only the ledger's transcribed summaries keep (one line per figure)."""
    figures: dict[str, list[str]] = {}
    for job, entry in cell_curves(plan):
        if entry.get("figure"):
            figures.setdefault(entry["figure"], []).append(job.name)
    doc = Path(plan.config.docs_path or ".")
    return [f"Learning curves of {', '.join(names)} (their run directories were deleted before the ledger kept "
            f"curves; the table's rows for them are transcribed):\n\n![learning curves, earlier cells]"
            f"({_relative(plan.output_dir / fig, doc)})" for fig, names in sorted(figures.items())]


def plot_learning_curves(plan: ExperimentPlan, path: Path) -> Path | None:
    """Validation action error (raw units, mean |a_pred - a_true|) over steps, one line per trained policy."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4))
    drawn = set()
    for job, entry in cell_curves(plan):
        if not entry.get(METRIC):
            continue  # a transcribed summary: its curve is in the figure its entry names
        ax.plot(entry["step"], entry[METRIC], color=HEAD_COLOURS.get(job.head),
                alpha=0.7, label=None if job.head in drawn else job.head)
        drawn.add(job.head)
    if not drawn:
        plt.close(fig)
        return None
    ax.set(xlabel="training step", ylabel="validation action error (raw units)", yscale="log",
           title="learning curves (one line per task x seed)")
    ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _relative(path: Path, doc: Path) -> str:
    return Path(os.path.relpath(path.resolve(), doc.parent.resolve())).as_posix()


def condition_text(train_config: str, head: str) -> str:
    from vla_lie_head.training import build_train_config

    backbone = build_train_config(train_config, head=head).policy.backbone
    if backbone.is_state_encoder:
        return "condition (a), privileged state (robot proprio + object poses, an MLP in place of the VLA)"
    return f"condition (b), the {backbone.name} VLA backbone on the rendered frames"


def goal_lines(plan: ExperimentPlan) -> list[str]:
    """How far each cell's episodes got: the task's goal predicates met at the end (``libero_eval.goal_progress``);
    cells whose records were written before the records carried them are named, not counted as zero."""
    from libero_eval.goal_progress import goal_progress, markdown
    from libero_eval.results import read_records

    progress, without = {}, []
    for name, path in plan.grid.items():
        p = goal_progress(read_records(path)).get(name) if path.is_file() else None
        if p is not None and p["with_goals"]:
            progress[name] = p
        elif path.is_file():
            without.append(name)
    if not progress and not without:
        return []
    lines = ["## How far the episodes got (goal predicates met at the end)", "",
             "Each of the task's BDDL goal predicates (e.g. one object in the basket), evaluated by LIBERO's own code "
             "on the final state of every episode; success is their conjunction.", ""]
    if progress:
        lines += [markdown(progress), ""]
    if without:
        lines += [f"* recorded before episode records carried the goal predicates (not counted): {', '.join(without)}",
                  ""]
    return lines


def write_closed_loop_doc(plan: ExperimentPlan) -> Path:
    """``docs/results_libero.md``: what ran, with which settings, what it cost, and the harness's report."""
    cfg = plan.config
    cl = cfg.closed_loop
    report = closed_loop_report_dir(cfg, plan.output_dir)
    report_md, report_json = report / "summary.md", report / "summary.json"
    body = report_md.read_text() if report_md.is_file() else "(no report yet)\n"
    summary = json.loads(report_json.read_text()) if report_json.is_file() else {}
    body = body.replace("# LIBERO evaluation report", "## The harness's report", 1)
    out = Path(cfg.docs_path)
    missing = missing_cells(plan)
    curves = plot_learning_curves(plan, plan.output_dir / "learning_curves.png")
    figures = [f"![success per head]({_relative(report / 'summary.png', out)})"]
    if curves is not None:
        figures.append(f"![learning curves]({_relative(curves, out)})")
    if _older_figures(plan):
        figures += ["", *_older_figures(plan)]
    lines = [f"# Trained heads in the real simulator (issue 23): {cfg.name}", "",
             "Written by `python scripts/run_experiment.py --config <the experiment's YAML>` "
             f"(mode {cfg.mode}, name {cfg.name}).", "",
             "## What ran", "",
             f"* suite {cl.suite}, tasks {cl.tasks}; heads {cfg.heads}; training seeds {cfg.seeds}; "
             f"{cl.trials_per_task} trials per task (the official initial states, OFT's protocol) x eval seeds "
             f"{cl.eval_seeds}",
             f"* {condition_text(cl.train_config, cfg.heads[0])}: `{cl.train_config}` (+ "
             f"{cl.train_overrides or 'no overrides'}), one policy per task x head x seed, trained on `{cl.data_dir}`",
             f"* {len(plan.grid)} policies in the grid, {len(plan.grid) * cl.trials_per_task * len(cl.eval_seeds)} "
             "episodes planned",
             f"* sampler seeding in the simulator: {cl.noise_seeding} (`libero_eval.protocol.NOISE_SEEDINGS`: 'chunk', "
             "a fresh noise seed per chunk; 'episode', one per episode)", *grid_lines(plan, missing), "",
             "## Cost (measured)", "", *cost_lines(plan), "", *training_lines(plan),
             *primary_lines(summary, complete=not missing, exploratory=cl.exploratory), *figures, "",
             *goal_lines(plan), body,
             "", "## Settings", "", "```json", json.dumps(to_dict(cl), indent=2), "```", ""]
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines))
    return out
