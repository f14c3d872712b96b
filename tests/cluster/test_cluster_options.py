"""The cluster options without a cluster: what each command refuses, and what a training task launches."""

from __future__ import annotations

import pytest

from libero_eval.config import load_job_config
from vla_lie_head.cli.cluster_flags import cluster_config, job_arguments
from vla_lie_head.cli.finetune import build_parser
from vla_lie_head.cluster.config import ClusterConfig
from vla_lie_head.cluster.training import rendezvous
from vla_lie_head.experiment.config import load_experiment_config


def test_the_trainers_get_the_arguments_without_the_cluster_options_however_spelled():
    argv = ["--cluster", "slurm", "--nodes=2", "--gpus-per-node", "8", "--head", "lie", "--la", "c.yaml",
            "--no-wait", "--set", "optim.lr=1e-4", "--part", "gpu", "run.log_every=5"]
    assert job_arguments(argv, build_parser()) == ["--head", "lie", "--set", "optim.lr=1e-4", "run.log_every=5"]
    cc = cluster_config(build_parser().parse_args(argv))
    assert (cc.engine, cc.nodes, cc.gpus_per_task, cc.partition, cc.wait) == ("slurm", 2, 8, "gpu", False)


def test_each_task_launches_its_machine_of_the_rendezvous():
    opts = rendezvous(["node07", "node08"], 1, 2, 8, 21000)
    as_dict = dict(zip(opts[1::2], opts[2::2]))
    assert opts[0] == "--multi_gpu" and as_dict["--machine_rank"] == "1" and as_dict["--num_machines"] == "2"
    assert as_dict["--num_processes"] == "16" and as_dict["--main_process_ip"] == "node07"
    assert rendezvous(["n"], 0, 1, 1, 21000)[0] != "--multi_gpu"  # one process: accelerate's simple launcher
    assert "--mixed_precision" not in rendezvous(["n"], 0, 2, 1, 1, with_config=True)  # the config file's own


@pytest.mark.parametrize("over, match", [
    ({"cluster": {"engine": "slurm"}, "shard": "0/2"}, "makes the shards itself"),
    ({"cluster": {"engine": "lsf"}}, "cluster.engine 'lsf'"),
    ({"cluster": {"engine": "slurm", "serve_policy": True, "wait": False}}, "must wait"),
    ({"cluster": {"engine": "slurm", "shards": 0}}, "cluster.shards must be >= 1"),
])
def test_evaluation_refuses_contradictions_in_one_line(over, match):
    with pytest.raises(ValueError, match=match):
        load_job_config(None, {"policies": ["zero"], **over})


def test_the_experiment_runs_only_the_study_on_slurm():
    with pytest.raises(ValueError, match="runs the geometry study"):
        load_experiment_config("configs/experiment_vla.yaml", ["cluster.engine=slurm"])
    assert load_experiment_config("configs/experiment_cpu.yaml", ["cluster.engine=slurm"]).cluster == \
        ClusterConfig(engine="slurm")


def test_the_shards_are_policy_major_slices_and_count_records_from_both_files(tmp_path):
    pytest.importorskip("libero.libero")
    import json

    from libero_eval.cluster import ShardPlan

    cfg = load_job_config(None, {"policies": ["random", "zero"], "tasks": [0, 1], "trials_per_task": 3,
                                 "out": str(tmp_path), "cluster": {"engine": "slurm", "shards": 2}})
    plan = ShardPlan(cfg)
    assert plan.count == 4 and plan.per_shard == [3, 3, 3, 3] and plan.sources == ["random"] * 2 + ["zero"] * 2
    assert plan.episodes[0] == plan.episodes[2] and not plan.episodes[0] & plan.episodes[1]  # a policy's slices
    assert plan.missing() == [0, 1, 2, 3]

    def rec(policy, key, error=None):
        seed, suite, task, trial = key
        return {"policy_id": policy, "policy_source": policy, "eval_seed": seed, "suite": suite, "task_id": task,
                "trial": trial, "error": error, "success": None if error else False}

    (tmp_path / "episodes.shard-3-of-4.jsonl").write_text(
        "".join(json.dumps(rec("zero", k)) + "\n" for k in plan.episodes[3]))
    first, *rest = sorted(plan.episodes[0])
    (tmp_path / "episodes.jsonl").write_text(  # an earlier local run: random's episodes of shard 0, one a crash
        json.dumps(rec("random", first, error="worker failed")) + "\n"
        + "".join(json.dumps(rec("random", k)) + "\n" for k in rest))
    assert plan.missing() == [0, 1, 2] and plan.recorded(0) == 2  # the crash is run again
    with pytest.raises(ValueError, match="sharded into 2 per policy; rerun with --shards 2"):
        ShardPlan(load_job_config(None, {**{"policies": ["random", "zero"], "tasks": [0, 1], "trials_per_task": 3},
                                         "out": str(tmp_path), "cluster": {"engine": "slurm", "shards": 3}}))
