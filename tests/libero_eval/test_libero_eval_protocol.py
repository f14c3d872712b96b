"""Protocol pieces without the simulator: seeds, proprio, gripper, shards, configs, bad input."""

import json
import math

import numpy as np
import pytest

from libero_eval.config import EvalJobConfig, load_job_config
from libero_eval.evaluate import parse_shard, parse_video_selection, shard_slice
from libero_eval.headless import default_libero_paths, libero_prompts_on_import, write_libero_config
from libero_eval.policies import RandomPolicy, ZeroPolicy, load_policy
from libero_eval.protocol import (
    chunk_noise_seed,
    eef_axis_angle,
    env_seed,
    observation_to_policy_input,
    postprocess_actions,
    validate_chunk,
)


def robosuite_quat2axisangle_ref(q):
    """float64 reference of robosuite's convention: angle 2 acos(w), no sign flip."""
    x, y, z, w = (float(v) for v in q)
    w = max(-1.0, min(1.0, w))
    den = math.sqrt(1.0 - w * w)
    if den < 1e-12:
        return np.zeros(3)
    return np.array([x, y, z]) * 2.0 * math.acos(w) / den


def test_seeds_are_stable_and_distinct():
    assert env_seed(0, "libero_10", 3, 7) == env_seed(0, "libero_10", 3, 7)
    seeds = {env_seed(s, "libero_10", t, k) for s in range(2) for t in range(10) for k in range(50)}
    assert len(seeds) == 1000 and all(0 <= s < 2**31 for s in seeds)
    assert chunk_noise_seed(0, "libero_10", 0, 0, 0) != chunk_noise_seed(0, "libero_10", 0, 0, 1)
    assert env_seed(0, "libero_10", 0, 0) == 2034347141  # pinned: a change would silently alter every episode


@pytest.mark.parametrize("q", [
    [0.99981815, -0.01216225, 0.0146372, -0.00122224],  # the Panda at home in libero_10: w < 0
    [0.9996, -0.0005, -0.0269, 0.0001],
    [0.1, 0.2, 0.3, 0.927],
    [0.0, 0.0, 0.0, 1.0],
])
def test_proprio_axis_angle_matches_robosuite_convention(q):
    q = np.asarray(q) / np.linalg.norm(q)
    np.testing.assert_allclose(eef_axis_angle(q), robosuite_quat2axisangle_ref(q), atol=1e-9)
    short = eef_axis_angle(q, "shortest")
    assert np.linalg.norm(short) <= math.pi + 1e-9
    with pytest.raises(ValueError, match="proprio_rotation"):
        eef_axis_angle(q, "euler")


def test_observation_to_policy_input_layout():
    rng = np.random.default_rng(0)
    obs = {"agentview_image": rng.integers(0, 255, (8, 6, 3), dtype=np.uint8),
           "robot0_eye_in_hand_image": rng.integers(0, 255, (8, 6, 3), dtype=np.uint8),
           "robot0_eef_pos": np.array([0.1, -0.2, 0.9]), "robot0_eef_quat": np.array([0.1, 0.2, 0.3, 0.927]),
           "robot0_gripper_qpos": np.array([0.02, -0.02])}
    out = observation_to_policy_input(obs)
    assert out["images"].shape == (2, 8, 6, 3) and out["images"].dtype == np.uint8
    np.testing.assert_array_equal(out["images"][0], obs["agentview_image"][::-1, ::-1])
    np.testing.assert_array_equal(out["images"][1], obs["robot0_eye_in_hand_image"][::-1, ::-1])
    assert out["proprio"].shape == (8,) and out["proprio"].dtype == np.float32
    np.testing.assert_allclose(out["proprio"][:3], obs["robot0_eef_pos"], atol=1e-7)
    q = obs["robot0_eef_quat"] / np.linalg.norm(obs["robot0_eef_quat"])
    np.testing.assert_allclose(out["proprio"][3:6], robosuite_quat2axisangle_ref(q), atol=1e-6)
    np.testing.assert_allclose(out["proprio"][6:], obs["robot0_gripper_qpos"], atol=1e-7)


def test_gripper_postprocessing():
    chunk = np.zeros((3, 7))
    chunk[:, -1] = [-0.3, 0.0, 0.7]
    chunk[:, 0] = 0.5
    out = postprocess_actions(chunk)
    np.testing.assert_array_equal(out[:, -1], [-1.0, 0.0, 1.0])  # > 0 closes; exactly 0 is sent as 0 (OFT's sign)
    np.testing.assert_array_equal(out[:, 0], chunk[:, 0])  # arm untouched
    oft = np.zeros((2, 7))
    oft[:, -1] = [0.9, 0.1]  # OFT checkpoints: 1 = open
    np.testing.assert_array_equal(postprocess_actions(oft, "oft")[:, -1], [-1.0, 1.0])
    oft[:, -1] = [0.5, 0.5]  # OFT: sign(2 * 0.5 - 1) = 0, inverted: still 0 (not -1)
    got = postprocess_actions(oft, "oft")[:, -1]
    np.testing.assert_array_equal(got, [0.0, 0.0])
    assert not np.signbit(got).any()  # +0.0 (OFT inverts its 0 to -0.0: the same action for the controller)
    with pytest.raises(ValueError, match="gripper_convention"):
        postprocess_actions(chunk, "inverted")
    with pytest.raises(ValueError, match="last dimension 7"):
        postprocess_actions(np.zeros((8, 6)))


def test_validate_chunk_errors():
    assert validate_chunk(np.zeros((2, 8, 7)), 2).shape == (2, 8, 7)
    with pytest.raises(ValueError, match=r"expected shape \(3, H, 7\)"):
        validate_chunk(np.zeros((2, 8, 7)), 3)
    with pytest.raises(ValueError, match="non-finite"):
        validate_chunk(np.full((1, 8, 7), np.nan), 1)


def test_baselines_are_pure_functions_of_the_noise_seed():
    batch = {"instruction": ["a", "b"], "noise_seed": [5, 9]}
    a = RandomPolicy().predict_action_chunk(batch)
    b = RandomPolicy().predict_action_chunk({"instruction": ["b"], "noise_seed": [9]})
    assert a.shape == (2, 8, 7) and np.abs(a).max() <= 1.0
    np.testing.assert_array_equal(a[1], b[0])
    z = ZeroPolicy().predict_action_chunk(batch)
    assert (z[..., :6] == 0).all() and (z[..., 6] == -1).all()


@pytest.mark.parametrize("text, expected", [(None, (0, 1)), ("0/1", (0, 1)), ("2/4", (2, 4))])
def test_parse_shard(text, expected):
    assert parse_shard(text) == expected


@pytest.mark.parametrize("text, match", [("3/2", r"index must be in 0..1"), ("2/2", r"0..1"), ("0/0", "count must be"),
                                         ("1-2", "form i/n"), ("a/b", "form i/n")])
def test_parse_shard_rejects_bad_specs(text, match):
    with pytest.raises(ValueError, match=match):
        parse_shard(text)


def test_shards_partition_the_episode_list():
    items = list(range(23))
    parts = [shard_slice(items, i, 4) for i in range(4)]
    assert sum(parts, []) == items and max(map(len, parts)) - min(map(len, parts)) <= 1


def test_video_selection():
    assert parse_video_selection(["2", "3:4"]) == (2, {(3, 4)})
    with pytest.raises(ValueError, match="task:trial"):
        parse_video_selection(["first"])


def test_config_errors(tmp_path):
    with pytest.raises(ValueError, match="unknown suite 'libero_11'"):
        EvalJobConfig(suite="libero_11")
    with pytest.raises(ValueError, match="trials_per_task"):
        EvalJobConfig(trials_per_task=0)
    bad = tmp_path / "job.yaml"
    bad.write_text("suite: libero_10\npolicies:\n  - {path: random, nmae: r}\n")
    with pytest.raises(KeyError, match=r"policies\[0\]: unknown field\(s\) \['nmae'\]"):
        load_job_config(str(bad))
    good = tmp_path / "ok.yaml"
    good.write_text("suite: libero_10\nseeds: [0, 1]\npolicies:\n  - random\n  - {path: zero, group: z}\n")
    cfg = load_job_config(str(good), {"workers": 3, "max_steps": None})
    assert cfg.workers == 3 and cfg.seeds == [0, 1] and cfg.policies[1].group == "z"


def test_policy_directory_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="not a directory and not a baseline"):
        load_policy(str(tmp_path / "nope"))
    d = tmp_path / "pol"
    d.mkdir()
    (d / "config.json").write_text(json.dumps({"policy": {}}))
    (d / "dataset_statistics.json").write_text("{}")
    with pytest.raises(FileNotFoundError, match=r"is missing \['model.safetensors'\]"):
        load_policy(str(d))


def test_unknown_task_and_suite_lookup():
    pytest.importorskip("libero.libero")
    from libero_eval.suites import select_tasks

    tasks = select_tasks("libero_10", ["0", "KITCHEN_SCENE8_put_both_moka_pots_on_the_stove"])
    assert [t.task_id for t in tasks] == [0, 8] and tasks[0].num_init_states == 50
    assert len(select_tasks("libero_10")) == 10
    with pytest.raises(ValueError, match=r"task id 10 out of range; valid ids are 0..9"):
        select_tasks("libero_10", [10])
    with pytest.raises(ValueError, match="unknown task 'make_tea'"):
        select_tasks("libero_10", ["make_tea"])
    with pytest.raises(ValueError, match="unknown suite"):
        select_tasks("libero_100x")


def test_libero_config_is_written_for_the_interactive_package(tmp_path):
    assert libero_prompts_on_import('answer = input("Do you want to specify a custom path? (Y/N)")')
    assert not libero_prompts_on_import("import os\n")
    pkg = tmp_path / "libero" / "libero"
    path = write_libero_config(tmp_path / "cfg", pkg)
    import yaml

    data = yaml.safe_load(path.read_text())
    assert data == default_libero_paths(pkg) and data["init_states"].endswith("init_files")


def test_a_saved_policy_directory_loads_with_its_labels(tmp_path):
    torch = pytest.importorskip("torch")
    from vla_lie_head.backbone import BackboneConfig
    from vla_lie_head.normalization import DatasetStatistics, DimensionStatistics
    from vla_lie_head.policy import PolicyConfig, VLAPolicy

    rng = np.random.default_rng(0)
    stats = DatasetStatistics(
        action=DimensionStatistics.from_samples(rng.uniform(-0.5, 0.5, (50, 7)), mask=np.array([True] * 6 + [False])),
        proprio=DimensionStatistics.from_samples(rng.normal(size=(50, 8))), num_transitions=50, num_trajectories=2,
        name="t")
    torch.manual_seed(0)
    cfg = PolicyConfig(backbone=BackboneConfig(name="tiny", image_size=56, seed=0), head={"name": "lie"})
    d = VLAPolicy(cfg, stats).save_pretrained(tmp_path / "lie-seed3")
    loaded = load_policy(str(d), training_seed=3)
    assert (loaded.policy_id, loaded.group, loaded.training_seed) == ("lie-seed3", "lie", 3)
    run_policy = VLAPolicy(cfg, stats).save_pretrained(tmp_path / "lie-seed4" / "policy")  # finetune.py's layout
    assert load_policy(str(run_policy)).policy_id == "lie-seed4"
    batch = {"images": rng.integers(0, 256, (2, 2, 64, 64, 3), dtype=np.uint8),
             "proprio": rng.normal(size=(2, 8)).astype(np.float32), "instruction": ["a", "b"], "noise_seed": [4, 5]}
    chunk = validate_chunk(loaded.policy.predict_action_chunk(batch), 2)
    single = loaded.policy.predict_action_chunk({k: v[1:] for k, v in batch.items()})
    np.testing.assert_allclose(chunk[1], single[0], atol=1e-5)  # a batch does not change a sample's actions


def test_episode_noise_seeding_gives_every_chunk_of_an_episode_the_same_seed():
    """'chunk' (the default, every record before the option): a fresh seed per chunk; 'episode': chunk 0's seed
    throughout, still distinct between trials; the worker rebuilds the spec from its fields."""
    from libero_eval.env import EpisodeSpec

    chunk = EpisodeSpec(0, "libero_10", 3, 5, 520)
    episode = EpisodeSpec(0, "libero_10", 3, 5, 520, noise_seeding="episode")
    assert len({chunk.noise_seed(k) for k in range(10)}) == 10
    assert {episode.noise_seed(k) for k in range(10)} == {chunk.noise_seed(0)}
    assert EpisodeSpec(0, "libero_10", 3, 6, 520, "episode").noise_seed(4) != episode.noise_seed(4)
    assert EpisodeSpec(**episode.__dict__) == episode  # what the pool sends a worker
    with pytest.raises(ValueError, match="noise_seeding 'trial': expected one of"):
        EvalJobConfig(policies=["zero"], noise_seeding="trial")
