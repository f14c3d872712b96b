"""Planning the experiment: the LIBERO-Long jobs without running them, and clear refusals."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from vla_lie_head.experiment import check_inputs, load_experiment_config, make_plan

ROOT = Path(__file__).resolve().parents[2]
LIBERO_YAML = ROOT / "configs" / "experiment_libero_long.yaml"


def _libero_cfg(tmp_path: Path, make_inputs: bool):
    ckpt, data = tmp_path / "openvla-7b", tmp_path / "libero_10_no_noops"
    if make_inputs:
        ckpt.mkdir()
        (ckpt / "config.json").write_text("{}")
        data.mkdir()
        (data / "KITCHEN_SCENE3_turn_on_the_stove_demo.hdf5").write_bytes(b"")
    return load_experiment_config(LIBERO_YAML, [f"libero.checkpoint_path={ckpt}", f"libero.data_dir={data}",
                                                f"libero.train_configs.l1={ROOT}/configs/libero_long_l1.yaml",
                                                f"libero.train_configs.euclidean={ROOT}/configs/libero_long_euclidean.yaml",
                                                f"libero.train_configs.lie={ROOT}/configs/libero_long_lie.yaml",
                                                f"libero.accelerate_config={ROOT}/configs/accelerate/ddp.yaml"])


def test_libero_plan_has_nine_trainings_and_nine_500_episode_evaluations(tmp_path):
    plan = make_plan(_libero_cfg(tmp_path, make_inputs=True))
    assert [j.name for j in plan.train_jobs] == [f"{h}-seed{s}" for h in ("l1", "euclidean", "lie") for s in (0, 1, 2)]
    assert all(j.command[:2] == ["accelerate", "launch"] and "--head" in j.command for j in plan.train_jobs)
    assert all(f"policy.backbone.checkpoint_path={tmp_path / 'openvla-7b'}" in j.command for j in plan.train_jobs)
    assert len(plan.eval_jobs) == 9 and all(e.episodes == 500 for e in plan.eval_jobs)
    assert all("--trials-per-task" in e.command and "libero_10" in e.command for e in plan.eval_jobs)
    assert plan.report_command and sum(c.endswith("episodes.jsonl") for c in plan.report_command) == 9
    text = plan.describe()
    assert "9 training jobs" in text and "4500 episodes" in text and "summary.md" in text
    check_inputs(plan.config)  # the inputs exist: no error


def test_missing_checkpoint_or_data_is_refused_with_both_named(tmp_path):
    cfg = _libero_cfg(tmp_path, make_inputs=False)
    with pytest.raises(FileNotFoundError) as e:
        check_inputs(cfg)
    assert "checkpoint_path" in str(e.value) and "data_dir" in str(e.value)


def test_dry_run_command_prints_the_plan_and_refuses(tmp_path):
    proc = subprocess.run([sys.executable, "scripts/run_experiment.py", "--config", str(LIBERO_YAML), "--dry-run",
                           "--set", f"libero.checkpoint_path={tmp_path}/nope"], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 2
    assert "9 training jobs" in proc.stdout and "500 episodes" in proc.stdout
    assert "OpenVLA checkpoint directory" in proc.stderr and "nope" in proc.stderr


def test_synthetic_plan_quick_and_full(tmp_path):
    cfg = load_experiment_config(ROOT / "configs" / "experiment_vla.yaml", [f"runs_dir={tmp_path}/runs",
                                                                           "docs_path=docs/results.md"])
    full, quick = make_plan(cfg), make_plan(cfg, quick=True)
    assert len(full.train_jobs) == 9 and len(quick.train_jobs) == 3 * len(cfg.synthetic.quick_seeds)
    assert any("optim.max_steps=40" in c for j in quick.train_jobs for c in j.command)
    assert "docs/results.md" in full.outputs and "docs/results.md" not in quick.outputs
    with pytest.raises(ValueError, match="--quick"):
        make_plan(_libero_cfg(tmp_path, make_inputs=False), quick=True)


def test_bad_experiment_configs_name_the_field(tmp_path):
    with pytest.raises(ValueError, match="heads"):
        load_experiment_config(None, ["heads=[l1,diffusion]"])
    with pytest.raises(KeyError, match="sedes"):
        load_experiment_config(None, ["sedes=[1]"])


def test_libero_plan_offers_the_so3xr3_head(tmp_path):
    cfg = _libero_cfg(tmp_path, make_inputs=True)
    cfg = load_experiment_config(LIBERO_YAML, [f"libero.checkpoint_path={cfg.libero.checkpoint_path}",
                                               f"libero.data_dir={cfg.libero.data_dir}",
                                               "heads=[l1,euclidean,lie,so3xr3]"])
    plan = make_plan(cfg)
    so3 = [j for j in plan.train_jobs if j.head == "so3xr3"]
    assert len(plan.train_jobs) == 12 and len(so3) == 3
    assert all("configs/libero_long_so3xr3.yaml" in j.command for j in so3)
    assert (ROOT / "configs" / "libero_long_so3xr3.yaml").is_file()


def test_default_experiment_is_the_geometry_study_and_dry_runs():
    proc = subprocess.run([sys.executable, "scripts/run_experiment.py", "--dry-run"], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    # 3 tasks x 6 heads x 5 seeds + the ablation's 24 (configs/study.yaml)
    assert "geometry study" in proc.stdout and "114 runs" in proc.stdout and "chunk/rot6d-seed4" in proc.stdout
    assert "keypose/lie-principal_log-state-seed0" in proc.stdout


CLOSED_LOOP_YAML = ROOT / "configs" / "experiment_libero_closed_loop.yaml"


def test_closed_loop_plan_trains_and_evaluates_one_policy_per_task_head_and_seed(tmp_path):
    pytest.importorskip("libero.libero")  # the task names come from LIBERO's registry
    cfg = load_experiment_config(CLOSED_LOOP_YAML, [f"closed_loop.data_dir={tmp_path}", f"runs_dir={tmp_path}/runs",
                                                    f"output_dir={tmp_path}/out",
                                                    f"closed_loop.train_config={ROOT}/configs/libero_state.yaml"])
    plan = make_plan(cfg)
    assert len(plan.train_jobs) == len(plan.eval_jobs) == 3 * 3 * 3
    names = [j.name for j in plan.train_jobs]
    assert len(set(names)) == 27 and "t7-lie-seed2" in names
    job = next(j for j in plan.train_jobs if j.name == "t1-euclidean-seed0")
    data = next(a for a in job.command if a.startswith("data.data_dir="))
    assert data.endswith("LIVING_ROOM_SCENE2_put_both_the_cream_cheese_box_and_the_butter_in_the_basket_demo.hdf5")
    ev = next(e for e in plan.eval_jobs if e.name == "t1-euclidean-seed0")
    cmd = " ".join(ev.command)
    assert "--tasks 1 " in cmd and "--trials-per-task 50" in cmd and "--group euclidean --training-seed 0" in cmd
    assert ev.episodes == 50 and ev.policy_dir == job.policy_dir and job.run_dir.name == "t1-euclidean-seed0"
    assert " ".join(plan.report_command).count("--compare") == 3
    with pytest.raises(FileNotFoundError, match=r"task 7's demos .*LIVING_ROOM_SCENE1.*not found \(record them"):
        check_inputs(cfg)
    with pytest.raises(ValueError, match="--quick exists only"):
        make_plan(cfg, quick=True)
