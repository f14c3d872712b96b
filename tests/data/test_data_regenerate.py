"""Regeneration (OFT's replay): the no-op rule, the replay bookkeeping with a stand-in env, and the simulator."""

from __future__ import annotations

import json
from types import SimpleNamespace

import h5py
import numpy as np
import pytest

from vla_lie_head.data import DataError, scan_file
from vla_lie_head.data.noops import is_noop, keep_mask
from vla_lie_head.data.regenerate import RegenerateConfig, regenerate_file
from vla_lie_head.data.writer import write_demo

from .conftest import make_demo, write_file

Z_OPEN, Z_CLOSE = [0, 0, 0, 0, 0, 0, -1.0], [0, 0, 0, 0, 0, 0, 1.0]
MOVE = [0.3, 0, 0, 0, 0, 0.1, -1.0]


def test_noop_rule_is_ofts():
    assert is_noop(np.array(Z_OPEN))                                   # first action: criterion 1 only
    assert not is_noop(np.array(MOVE))
    assert is_noop(np.array(Z_OPEN), np.array(MOVE))                    # still, same gripper
    assert not is_noop(np.array(Z_CLOSE), np.array(MOVE))              # still but the gripper changes: kept
    assert is_noop(np.array([5e-5, 0, 0, 0, 0, 0, -1]), np.array(MOVE))
    acts = np.array([Z_OPEN, Z_OPEN, MOVE, Z_OPEN, MOVE, Z_CLOSE, Z_CLOSE, Z_CLOSE])
    assert keep_mask(acts).tolist() == [False, False, True, False, True, True, False, False]


class FakeEnv:
    """The slice of LIBERO's env API the replay uses; success once x > success_x."""

    def __init__(self, success_x: float):
        self.success_x, self.steps = success_x, 0
        self.sim = SimpleNamespace(get_state=lambda: SimpleNamespace(flatten=lambda: np.r_[self.x, self.steps, np.zeros(10)]))

    def reset(self):
        self.x = 0.0

    def set_init_state(self, state):
        self.x = float(state[0])
        return self._obs()

    def _obs(self):
        img = np.full((8, 8, 3), int(self.x * 10) % 255, np.uint8)
        return {"robot0_gripper_qpos": np.array([0.04, -0.04]), "robot0_joint_pos": np.zeros(7),
                "robot0_eef_pos": np.array([self.x, 0, 1.0]), "robot0_eef_quat": np.array([0, 0, 0, 1.0]),
                "agentview_image": img, "robot0_eye_in_hand_image": img}

    def step(self, action):
        self.steps += 1
        self.x += float(action[0])
        return self._obs(), 0.0, self.x > self.success_x, {}


def _raw_file(tmp_path, actions_list):
    demos = []
    for i, acts in enumerate(actions_list):
        d, _ = make_demo(T=len(acts), size=8, seed=i)
        d.actions = np.array(acts, dtype=np.float64)
        d.states[0, 0] = 0.0
        demos.append(d)
    return write_file(tmp_path / "KITCHEN_SCENE1_do_it_demo.hdf5", demos, "released", instruction="do it")


def test_replay_keeps_successes_drops_noops_and_records_like_oft(tmp_path):
    ok = [Z_OPEN, MOVE, Z_OPEN, MOVE, Z_CLOSE, Z_CLOSE, MOVE]        # x reaches 0.9 > 0.5: success
    bad = [Z_OPEN, MOVE]                                             # x = 0.3: failure
    src = _raw_file(tmp_path, [ok, bad])
    dst = tmp_path / "out" / src.name
    env = FakeEnv(success_x=0.5)
    cfg = RegenerateConfig(wait_steps=3)
    report = regenerate_file(src, dst, env, cfg, quat2axisangle=lambda q: np.zeros(3))
    assert report["demos"]["demo_0"] == {"success": True, "steps": 4, "noops": 3}
    assert report["demos"]["demo_1"]["success"] is False and report["kept"] == 1
    with h5py.File(src) as fin, h5py.File(dst) as fout:
        assert list(fout["data"].keys()) == ["demo_0"]
        d, o = fout["data/demo_0"], fin["data/demo_0"]
        np.testing.assert_array_equal(d["actions"][()], np.array(ok)[keep_mask(np.array(ok))])
        np.testing.assert_array_equal(d["states"][0], o["states"][0])             # OFT copies states[0]
        np.testing.assert_array_equal(d["robot_states"][0], o["robot_states"][0])
        np.testing.assert_allclose(d["obs/ee_states"][:, 0], [0.0, 0.3, 0.6, 0.6])  # obs before each action
        assert not dict(fout["data"].attrs) and d["dones"][-1] == 1   # OFT writes no data attributes
    rec = scan_file(dst)[0][0]
    assert rec.layout == "regenerated" and rec.instruction == "do it"
    # keep_failed writes the failure too; with no success at all nothing is written
    assert regenerate_file(src, tmp_path / "kf" / src.name, FakeEnv(0.5), RegenerateConfig(wait_steps=0, keep_failed=True),
                           quat2axisangle=lambda q: np.zeros(3))["kept"] == 2
    none = regenerate_file(src, tmp_path / "none" / src.name, FakeEnv(99.0), cfg, quat2axisangle=lambda q: np.zeros(3))
    assert none["kept"] == 0 and not (tmp_path / "none" / src.name).exists()


def test_a_raw_layout_file_has_no_images_and_the_replay_renders_them(tmp_path):
    d, _ = make_demo(T=3, size=8)
    d.actions = np.array([MOVE, MOVE, MOVE], dtype=np.float64)
    d.states[0, 0] = 0.0
    d.agentview_rgb = d.eye_in_hand_rgb = None  # the scripted recorder renders no camera
    src = tmp_path / "KITCHEN_SCENE1_do_it_demo.hdf5"
    with h5py.File(src, "w") as fh:
        write_demo(fh.create_group("data"), "demo_0", d, "raw")
    with h5py.File(src) as fh:
        g = fh["data/demo_0"]
        assert set(g["obs"]) == {"ee_ori", "ee_pos", "ee_states", "gripper_states", "joint_states"}
        assert g.attrs["model_file"] == "<xml/>" and g.attrs["num_samples"] == 3
        np.testing.assert_array_equal(g.attrs["init_state"], d.states[0])
    with h5py.File(tmp_path / "released.hdf5", "w") as fh, pytest.raises(ValueError, match="agentview_rgb is None"):
        write_demo(fh.create_group("data"), "demo_0", d, "released")
    dst = tmp_path / "out" / src.name
    report = regenerate_file(src, dst, FakeEnv(success_x=0.5), RegenerateConfig(wait_steps=0),
                             quat2axisangle=lambda q: np.zeros(3))
    assert report["kept"] == 1
    with h5py.File(dst) as fh:
        assert fh["data/demo_0/obs/agentview_rgb"].shape == (3, 8, 8, 3)
        assert fh["data/demo_0/obs/eye_in_hand_rgb"].shape == (3, 8, 8, 3)


def test_regenerating_without_cameras_writes_every_array_but_the_frames(tmp_path):
    src = _raw_file(tmp_path, [[Z_OPEN, MOVE, MOVE, Z_CLOSE, MOVE]])
    kw = dict(quat2axisangle=lambda q: np.zeros(3))
    regenerate_file(src, tmp_path / "frames" / src.name, FakeEnv(0.5), RegenerateConfig(wait_steps=2), **kw)
    regenerate_file(src, tmp_path / "none" / src.name, FakeEnv(0.5), RegenerateConfig(wait_steps=2, cameras=False),
                    **kw)
    with h5py.File(tmp_path / "frames" / src.name) as a, h5py.File(tmp_path / "none" / src.name) as b:
        ga, gb = a["data/demo_0"], b["data/demo_0"]
        assert set(ga["obs"]) - set(gb["obs"]) == {"agentview_rgb", "eye_in_hand_rgb"}
        for key in ("actions", "states", "robot_states", "dones", *(f"obs/{k}" for k in gb["obs"])):
            np.testing.assert_array_equal(ga[key][()], gb[key][()])
        assert set(ga.attrs) == set(gb.attrs)
        for k in ga.attrs:
            np.testing.assert_array_equal(ga.attrs[k], gb.attrs[k])
    with pytest.raises(DataError, match=r"none/KITCHEN_SCENE1_do_it_demo.hdf5: data/demo_0/obs/agentview_rgb: missing"):
        scan_file(tmp_path / "none" / src.name)
    assert scan_file(tmp_path / "none" / src.name, images=False)[0][0].image_shapes == ()
    d, _ = make_demo(T=2, size=8)
    with h5py.File(tmp_path / "r.hdf5", "w") as fh, pytest.raises(ValueError, match="regenerated layout only"):
        write_demo(fh.create_group("data"), "demo_0", d, "released", images=False)


def test_a_summary_from_before_the_cameras_field_reads_as_rendered(tmp_path):
    """Directories regenerated before ``cameras`` existed hold summaries without it: they were rendered."""
    from vla_lie_head.data.regenerate import merge_metainfo

    meta, cfg = tmp_path / "libero_10_metainfo.json", RegenerateConfig(resolution=128)
    old = {k: v for k, v in cfg.__dict__.items() if k != "cameras"}
    meta.write_text(json.dumps({"suite": "libero_10", "config": old, "files": [_report("a_demo.hdf5", 2)]}))
    assert merge_metainfo(meta, "libero_10", cfg, [_report("b_demo.hdf5", 1)])["kept"] == 3
    with pytest.raises(ValueError, match="another --target-dir"):
        merge_metainfo(meta, "libero_10", RegenerateConfig(resolution=128, cameras=False), [_report("c_demo.hdf5", 1)])


@pytest.mark.sim
def test_regenerate_one_short_libero_10_demo_in_the_simulator(tmp_path):
    from vla_lie_head.data.regenerate import configure_headless, make_libero_env

    configure_headless()
    from libero.libero import benchmark

    suite = benchmark.get_benchmark_dict()["libero_10"]()
    task = suite.get_task(0)
    init = np.asarray(suite.get_task_init_states(0)[0], dtype=np.float64)
    acts = np.array([Z_OPEN, Z_OPEN, [0.5, 0, 0, 0, 0, 0, -1], [0, 0.5, 0, 0, 0, 0.2, -1], Z_OPEN,
                     [0, 0, 0.5, 0, 0, 0, -1], Z_CLOSE, Z_CLOSE])
    T = len(acts)
    d, _ = make_demo(T=T, size=128)
    d.actions, d.states = acts, np.repeat(init[None], T, 0)
    # LIBERO's problem_info may differ from the file name (29 of 130 tasks): make it differ here, so that
    # only the file name can give task.language
    src = write_file(tmp_path / f"{task.name}_demo.hdf5", [d], "released", instruction="pick up the akita bowl")
    res = 128
    env = make_libero_env(task, res)
    try:
        report = regenerate_file(src, tmp_path / "out" / src.name, env, RegenerateConfig(resolution=res, keep_failed=True))
        # without cameras (stubbed sensors, nothing rendered): every array but the frames bit-identical
        regenerate_file(src, tmp_path / "blind" / src.name, env,
                        RegenerateConfig(resolution=res, keep_failed=True, cameras=False))
    finally:
        env.close()
    with h5py.File(tmp_path / "out" / src.name) as a, h5py.File(tmp_path / "blind" / src.name) as b:
        assert set(a["data/demo_0/obs"]) - set(b["data/demo_0/obs"]) == {"agentview_rgb", "eye_in_hand_rgb"}
        for key in ("actions", "states", "robot_states", *(f"obs/{k}" for k in b["data/demo_0/obs"])):
            np.testing.assert_array_equal(a["data/demo_0"][key][()], b["data/demo_0"][key][()])
    assert report["demos"]["demo_0"]["noops"] == 4 and report["demos"]["demo_0"]["steps"] == 4
    assert report["demos"]["demo_0"]["success"] is False         # a few random steps do not solve the task
    rec = scan_file(tmp_path / "out" / src.name)[0][0]
    assert rec.length == 4 and rec.image_shapes == ((res, res), (res, res)) and rec.instruction == task.language
    with h5py.File(tmp_path / "out" / src.name) as fh:
        assert "problem_info" not in fh["data"].attrs
        g = fh["data/demo_0"]
        np.testing.assert_array_equal(g["states"][0], init)
        img = g["obs/agentview_rgb"][()]
        assert img.std() > 5                                      # a rendered scene, not a blank frame
        ee = g["obs/ee_states"][()]
        assert np.isfinite(ee).all() and np.linalg.norm(ee[-1, :3] - ee[0, :3]) > 0.005   # the arm moved
        np.testing.assert_allclose(np.linalg.norm(fh["data/demo_0/robot_states"][1, 5:9]), 1.0, atol=1e-6)


def _report(name: str, kept: int) -> dict:
    return {"file": name, "demos": {f"demo_{i}": {"success": True} for i in range(kept)}, "kept": kept, "noops": 1}


def test_regenerating_tasks_side_by_side_keeps_every_files_summary(tmp_path):
    """One process per task into one directory: the second's summary adds to the first's, not replaces it."""
    from vla_lie_head.data.regenerate import merge_metainfo

    meta, cfg = tmp_path / "libero_10_metainfo.json", RegenerateConfig(resolution=128)
    merge_metainfo(meta, "libero_10", cfg, [_report("b_demo.hdf5", 3)])
    merged = merge_metainfo(meta, "libero_10", cfg, [_report("a_demo.hdf5", 2)])
    assert [r["file"] for r in merged["files"]] == ["a_demo.hdf5", "b_demo.hdf5"]
    assert (merged["demos"], merged["kept"], merged["noops"]) == (5, 5, 2)
    again = merge_metainfo(meta, "libero_10", cfg, [_report("b_demo.hdf5", 1)])  # a rerun replaces its own file
    assert (again["kept"], len(again["files"])) == (3, 2)
    with pytest.raises(ValueError, match=r"libero_10_metainfo.json.*another --target-dir"):
        merge_metainfo(meta, "libero_10", RegenerateConfig(resolution=256), [_report("c_demo.hdf5", 1)])
    assert len(json.loads(meta.read_text())["files"]) == 2  # the refused run changed nothing


def test_expert_actions_ride_along_with_their_kept_actions_and_become_the_labels_on_request(tmp_path):
    """A DART recording (libero_eval/scripted/execution_noise.py): ``actions`` were executed (and are replayed),
    ``expert_actions`` are the clean labels; the no-op rule drops a step from both, and a reader asked for
    ``action_key="expert_actions"`` trains on the labels with the same proprio."""
    executed = np.array([Z_OPEN, MOVE, Z_OPEN, MOVE, Z_CLOSE, Z_CLOSE, MOVE], dtype=np.float64)
    labels = executed.copy()
    labels[:, 0] -= 0.05  # the perturbation, undone
    d, _ = make_demo(T=len(executed), size=8)
    d.actions, d.expert_actions, d.agentview_rgb, d.eye_in_hand_rgb = executed, labels, None, None
    d.states[0, 0] = 0.0
    src = tmp_path / "raw" / "KITCHEN_SCENE1_do_it_demo.hdf5"
    src.parent.mkdir()
    with h5py.File(src, "w") as fh:
        write_demo(fh.create_group("data"), "demo_0", d, "raw")
    dst = tmp_path / "out" / src.name
    kw = dict(quat2axisangle=lambda q: np.zeros(3))
    assert regenerate_file(src, dst, FakeEnv(0.5), RegenerateConfig(wait_steps=0, cameras=False), **kw)["kept"] == 1
    keep = keep_mask(executed)
    with h5py.File(dst) as fh:
        np.testing.assert_array_equal(fh["data/demo_0/actions"][()], executed[keep])
        np.testing.assert_array_equal(fh["data/demo_0/expert_actions"][()], labels[keep])
    plain = scan_file(dst, images=False)[0][0]
    taught = scan_file(dst, images=False, action_key="expert_actions")[0][0]
    np.testing.assert_allclose(plain.actions, executed[keep])
    np.testing.assert_allclose(taught.actions, labels[keep])
    np.testing.assert_array_equal(plain.proprio, taught.proprio)
    # a file without labels, or with labels of another length, is refused by name
    (tmp_path / "old").mkdir()
    old = _raw_file(tmp_path / "old", [[MOVE, MOVE]])
    with pytest.raises(DataError, match=r"data/demo_0/expert_actions: missing"):
        scan_file(old, action_key="expert_actions")
    with h5py.File(dst, "a") as fh:
        del fh["data/demo_0/expert_actions"]
        fh["data/demo_0"].create_dataset("expert_actions", data=labels[:2])
    with pytest.raises(DataError, match=r"data/demo_0/expert_actions: shape \(2, 7\), expected \(4, 7\)"):
        scan_file(dst, images=False, action_key="expert_actions")
    with pytest.raises(ValueError, match="action_key 'labels'"):
        scan_file(dst, images=False, action_key="labels")
    d.expert_actions = labels[:3]
    with h5py.File(tmp_path / "bad.hdf5", "w") as fh, pytest.raises(ValueError, match="expert_actions has shape"):
        write_demo(fh.create_group("data"), "demo_0", d, "raw")


def test_the_data_config_names_a_bad_label_key():
    from vla_lie_head.data.dataset import LiberoDataConfig

    with pytest.raises(ValueError, match="LiberoDataConfig.action_key must be one of"):
        LiberoDataConfig(action_key="expert")
