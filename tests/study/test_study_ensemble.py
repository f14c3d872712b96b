"""Seed ensembles (study/ensemble.py) reproduce the solo runs; the split truth draws are the old ones.

Tolerances: the ``loop`` mode is bit-identical to ``train_run`` (separate graphs, the same kernels, and the
foreach AdamW is the same update maths); ``vmap`` batches the kernels (and uses the math attention
kernel), so after 12 steps at lr 2e-3 parameters agree to 1e-3 absolute and the curve to 1e-4 (measured
~1e-4 and ~1e-6 after 30 steps).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from vla_lie_head.study.config import load_study_config
from vla_lie_head.study.ensemble import draw_truths, train_ensemble
from vla_lie_head.study.ensemble_runner import group_jobs, run_ensemble_job
from vla_lie_head.study.poses import categorical, poses_to_actions, rotvec_to_matrix
from vla_lie_head.study.runner import _run_job, effective_configs, head_settings, make_jobs
from vla_lie_head.study.task_chunk import ChunkTask
from vla_lie_head.study.task_keypose import KeyposeTask
from vla_lie_head.study.train import train_run
from vla_lie_head.utils.config import to_dict

TINY = {"steps": 12, "eval_every": 6, "val_scenes": 4, "val_samples": 2, "pool_scenes": 256}
TINY_EVAL = {"test_scenes": 4, "test_truth": 4, "num_samples": 4, "cost_repeats": 1, "closed_loop_episodes": 4}


def _solo_and_ensemble(task_name: str, head: str, mode: str, config: str = "configs/study.yaml"):
    cfg = load_study_config(config, updates={"quick": {"train_overrides": TINY, "eval_overrides": TINY_EVAL}})
    train, _, _, _ = effective_configs(cfg, True)
    task, settings = cfg.task_configs.build(task_name), head_settings(cfg, task_name)
    solo = []
    for seed in (0, 1):
        policy, curve = train_run(task, head, seed, train, settings)
        solo.append((policy, curve, torch.get_rng_state()))
    return solo, train_ensemble(task, head, [0, 1], train, settings, mode=mode)


@pytest.mark.parametrize("task_name,head", [("keypose", "lie"), ("keypose", "l1"), ("chunk", "rotmat9")])
def test_loop_ensemble_is_bit_identical_to_solo_runs(task_name, head):
    torch.set_num_threads(1)
    solo, members = _solo_and_ensemble(task_name, head, "loop")
    for (policy, curve, rng_state), m in zip(solo, members):
        for (name, a), b in zip(policy.state_dict().items(), m.policy.state_dict().values()):
            assert torch.equal(a, b), name
        assert [{k: v for k, v in r.items() if k != "seconds"} for r in curve] == \
               [{k: v for k, v in r.items() if k != "seconds"} for r in m.curve]
        assert torch.equal(rng_state, m.noise.get_state())  # the global RNG a solo run leaves behind


@pytest.mark.parametrize("task_name,head,config", [
    ("keypose", "lie", "configs/study.yaml"), ("keypose", "rotmat9", "configs/study.yaml"),
    ("chunk", "lie", "configs/study.yaml"),
    ("delta", "lie", "configs/study_adaln.yaml"),  # adaLN blocks and the executed embedding under vmap
])
def test_vmap_ensemble_matches_solo_runs_to_float32_tolerance(task_name, head, config):
    torch.set_num_threads(1)
    solo, members = _solo_and_ensemble(task_name, head, "vmap", config)
    for (policy, curve, rng_state), m in zip(solo, members):
        for (name, a), b in zip(policy.state_dict().items(), m.policy.state_dict().values()):
            assert torch.allclose(a, b, rtol=0, atol=1e-3), name
        for r, q in zip(curve, m.curve, strict=True):
            for k in ("train_loss", "val_loss", "val_energy"):
                assert r[k] == pytest.approx(q[k], rel=1e-4, abs=1e-4), k
        assert torch.equal(rng_state, m.noise.get_state())


def _old_chunk_truth(task: ChunkTask, scenes, m, rng):
    """ChunkTask.sample_truth before the split into truth_draws / truth_from_draws."""
    k = categorical(rng, scenes.params["weights"], m)
    screws = np.take_along_axis(scenes.params["screws"], k[..., None], 1)
    lo, hi = np.log(task.cfg.gamma_range)
    gamma = np.exp(rng.uniform(lo, hi, k.shape))
    return task._chunks(screws, scenes.params["p"], gamma)


def _old_keypose_truth(task: KeyposeTask, scenes, m, rng):
    """KeyposeTask.sample_truth before the split."""
    c, n = task.cfg, len(scenes)
    rot, trans = task._grasps(scenes)
    k = categorical(rng, scenes.params["weights"], m)
    R = np.take_along_axis(rot, k[..., None, None], 1)
    p = np.take_along_axis(trans, k[..., None], 1)
    R = R @ rotvec_to_matrix(rng.normal(size=(n, m, 3)) * c.jitter_rot)
    p = p + rng.normal(size=(n, m, 3)) * c.jitter_trans
    return poses_to_actions(R, p, task.rot_scale, task.grip)[:, :, None]


@pytest.mark.parametrize("task,old", [(ChunkTask(), _old_chunk_truth), (KeyposeTask(), _old_keypose_truth)])
def test_split_truth_draws_are_the_old_draws_and_batch_across_generators(task, old):
    scenes = task.draw_scenes(64, np.random.default_rng(3))
    for m in (1, 3):
        a, b = np.random.default_rng(5), np.random.default_rng(5)
        assert np.array_equal(task.sample_truth(scenes, m, a), old(task, scenes, m, b))
        assert a.random() == b.random()  # the generators are left in the same state
    subs = [scenes.subset(np.arange(i, 64, 3)) for i in range(3)]
    joint = draw_truths(task, subs, [np.random.default_rng(s) for s in range(3)])
    for sub, s, got in zip(subs, range(3), joint, strict=True):
        assert np.array_equal(got, task.sample_truth(sub, 1, np.random.default_rng(s)))


def test_ensemble_job_writes_the_solo_jobs_results(tmp_path):
    """run_ensemble_job's result files equal _run_job's (loop mode: bit-identical), and the flag leaves the key."""
    torch.set_num_threads(1)
    base = {"tasks": ["keypose"], "heads": ["rot6d"], "seeds": [0, 1]}
    solo_cfg = load_study_config("configs/study.yaml", updates={**base, **_updates(tmp_path / "solo")})
    ens_cfg = load_study_config("configs/study.yaml", updates={**base, **_updates(tmp_path / "ens", True)})
    solo_jobs, _ = make_jobs(solo_cfg, True)
    ens_jobs, _ = make_jobs(ens_cfg, True)
    assert [j.key for j in solo_jobs] == [j.key for j in ens_jobs]
    for j in solo_jobs:
        assert _run_job(to_dict(solo_cfg), j, True, str(tmp_path / "solo_runs"))["status"] == "ok"
    (group,) = group_jobs(ens_jobs)
    res = run_ensemble_job(to_dict(ens_cfg), group, True, str(tmp_path / "ens_runs"), mode="loop")
    assert [r["status"] for r in res] == ["ok", "ok"]
    for a, b in zip(solo_jobs, ens_jobs):
        ra, rb = json.loads(a.path.read_text()), json.loads(b.path.read_text())
        strip = lambda c: [{k: v for k, v in r.items() if k != "seconds"} for r in c]  # noqa: E731
        assert strip(ra["curve"]) == strip(rb["curve"])
        ma = {k: v for k, v in ra["metrics"].items() if k != "cost_ms_per_chunk"}
        mb = {k: v for k, v in rb["metrics"].items() if k != "cost_ms_per_chunk"}
        assert ma == mb
        assert rb["ensemble"]["seeds"] == [0, 1]


def _updates(out, ensemble: bool = False) -> dict:
    return {"output_dir": str(out), "runs_dir": str(out) + "_runs",
            "quick": {"seeds": [0, 1], "train_overrides": {**TINY, "ensemble_seeds": ensemble},
                      "eval_overrides": TINY_EVAL}}
