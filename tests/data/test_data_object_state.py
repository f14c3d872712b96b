"""Object poses from stored states (the privileged-state condition): layout, agreement with MuJoCo, errors.

A tiny MJCF scene stands in for a LIBERO one: a robot joint, two free objects named as robosuite names
them (``<object>_main`` bodies), an articulated fixture. The live LIBERO scene is checked in
``tests/libero_eval/test_libero_eval_state_policy_sim.py``.
"""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from vla_lie_head.data import DataError, LiberoDataConfig, build_datasets, collate_batch
from vla_lie_head.data.object_state import POSE_DIM, free_objects, poses_from_privileged, poses_from_states
from vla_lie_head.data.writer import DemoArrays, write_demo

mujoco = pytest.importorskip("mujoco")

SCENE_XML = """<mujoco model="tiny_scene">
  <worldbody>
    <body name="robot0_base"><joint name="robot0_joint1" type="hinge" axis="0 0 1"/>
      <geom type="sphere" size="0.05"/></body>
    <body name="cream_cheese_1_main" pos="0.1 0 0.02"><freejoint name="cream_cheese_1_joint0"/>
      <geom type="box" size="0.03 0.02 0.01"/></body>
    <body name="door_1" pos="0 0.3 0"><joint name="door_1_hinge" type="hinge" axis="0 0 1"/>
      <geom type="box" size="0.1 0.01 0.1"/></body>
    <body name="alphabet_soup_1_main" pos="-0.1 0 0.04"><freejoint name="alphabet_soup_1_joint0"/>
      <geom type="cylinder" size="0.03 0.04"/></body>
  </worldbody>
</mujoco>"""
NAMES = ["alphabet_soup_1", "cream_cheese_1"]  # name order


def random_states(T: int, seed: int = 0) -> tuple[np.ndarray, list[dict]]:
    """(T, 1 + nq + nv) flattened states and, per row, MuJoCo's own body poses (what the simulator reports)."""
    model = mujoco.MjModel.from_xml_string(SCENE_XML)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(seed)
    rows, live = [], []
    for t in range(T):
        qpos = rng.normal(size=model.nq)
        for name in NAMES:
            adr = model.jnt_qposadr[model.joint(f"{name}_joint0").id]
            q = rng.normal(size=4)
            if t == 0:
                q = np.array([1e-9, 1.0, 0.0, 0.0])  # a half turn: the quaternion-sign regime
            qpos[adr + 3:adr + 7] = q / np.linalg.norm(q) * (-1.0 if t % 2 else 1.0)
        data.qpos[:] = qpos
        mujoco.mj_kinematics(model, data)
        rows.append(np.concatenate([[0.002 * t], qpos, rng.normal(size=model.nv)]))
        objects = {}
        for name in NAMES:
            body = model.body(f"{name}_main").id
            w, x, y, z = data.xquat[body]
            objects[name] = {"pos": data.xpos[body].copy(), "quat": np.array([x, y, z, w])}
        live.append(objects)
    return np.stack(rows), live


def test_stored_states_give_the_simulators_body_poses_in_name_order():
    states, live = random_states(6)
    assert free_objects(SCENE_XML) == {"alphabet_soup_1": 1 + 7 + 1, "cream_cheese_1": 1}  # after hinge, free, hinge
    names, poses = poses_from_states(states, SCENE_XML)
    assert names == NAMES and poses.shape == (6, POSE_DIM * 2)
    for t in range(6):
        np.testing.assert_allclose(poses[t], poses_from_privileged(live[t], names), atol=1e-12)
    rot = poses[:, 3:9].reshape(6, 2, 3)  # two orthonormal columns, whatever the quaternion's sign
    np.testing.assert_allclose(np.einsum("tij,tkj->tik", rot, rot), np.broadcast_to(np.eye(2), (6, 2, 2)), atol=1e-12)
    np.testing.assert_allclose(poses[0, 3:9], [1, 0, 0, 0, -1, 0], atol=1e-8)  # the half turn about x


def test_the_robots_and_fixtures_joints_are_not_objects():
    assert list(free_objects(SCENE_XML)) == NAMES


def test_unknown_objects_and_a_broken_model_are_named():
    states, live = random_states(2)
    with pytest.raises(ValueError, match="butter_1"):
        poses_from_states(states, SCENE_XML, ["butter_1"], where="f.hdf5: data/demo_0")
    with pytest.raises(ValueError, match="f.hdf5: data/demo_0: the stored model XML does not compile"):
        poses_from_states(states, "<mujoco><worldbody><body><geom type='mesh' mesh='gone'/></body></worldbody></mujoco>",
                          where="f.hdf5: data/demo_0")
    with pytest.raises(KeyError, match="trained on another task"):
        poses_from_privileged(live[0], ["butter_1"])


def write_state_file(path, T: int = 12, demos: int = 3, model_file: str | None = SCENE_XML,
                     images: bool = True) -> None:
    rng = np.random.default_rng(1)
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        for i in range(demos):
            states, _ = random_states(T, seed=10 + i)
            demo = DemoArrays(actions=rng.uniform(-1, 1, (T, 7)), agentview_rgb=np.zeros((T, 8, 8, 3), np.uint8),
                              eye_in_hand_rgb=np.zeros((T, 8, 8, 3), np.uint8), ee_states=rng.normal(size=(T, 6)),
                              gripper_states=rng.normal(size=(T, 2)) * 0.01, joint_states=rng.normal(size=(T, 7)),
                              states=states, robot_states=rng.normal(size=(T, 9)),
                              attrs={} if model_file is None else {"model_file": model_file})
            write_demo(data, f"demo_{i}", demo, "regenerated", images=images)


FILE = "LIVING_ROOM_SCENE2_put_both_the_alphabet_soup_and_the_cream_cheese_in_the_basket_demo.hdf5"


def test_a_state_dataset_appends_object_poses_and_reads_no_frames(tmp_path):
    write_state_file(tmp_path / FILE)
    train, val, stats = build_datasets(LiberoDataConfig(data_dir=str(tmp_path), observation="state", chunk_size=4,
                                                        val_fraction=0.34))
    assert stats.proprio.dim == 8 + 2 * POSE_DIM and train.records[0].objects == tuple(NAMES)
    sample = train[0]
    assert "images" not in sample and sample["proprio"].shape == (8 + 2 * POSE_DIM,)
    batch = collate_batch([train[0], train[1]])
    assert "images" not in batch and batch["proprio"].shape == (2, 8 + 2 * POSE_DIM)
    rec = train.records[0]
    with h5py.File(tmp_path / FILE) as f:
        g = f["data"][rec.demo]
        _, want = poses_from_states(g["states"][()], SCENE_XML)
        np.testing.assert_allclose(rec.proprio[:, 8:], want, atol=1e-6)
        np.testing.assert_allclose(rec.proprio[:, :6], g["obs/ee_states"][()], atol=1e-6)
    images, _, _ = build_datasets(LiberoDataConfig(data_dir=str(tmp_path), chunk_size=4, image_size=8))
    assert images.records[0].proprio.shape[1] == 8 and "images" in images[0]  # the VLA's input is unchanged


def test_a_state_dataset_trains_on_files_regenerated_without_cameras_and_the_vla_refuses_them(tmp_path):
    """``regenerate_libero_dataset.py --no-cameras`` writes no frames: the privileged-state reader takes the
    file as it is (same poses and proprio as the file with frames), a reader of frames names the missing key."""
    for sub in ("frames", "none"):
        (tmp_path / sub).mkdir()
    write_state_file(tmp_path / "frames" / FILE)
    write_state_file(tmp_path / "none" / FILE, images=False)
    with h5py.File(tmp_path / "none" / FILE) as f:
        assert "agentview_rgb" not in f["data/demo_0/obs"] and "eye_in_hand_rgb" not in f["data/demo_0/obs"]
    cfg = dict(observation="state", chunk_size=4, val_fraction=0.0)
    with_frames, _, stats_f = build_datasets(LiberoDataConfig(data_dir=str(tmp_path / "frames"), **cfg))
    without, _, stats_n = build_datasets(LiberoDataConfig(data_dir=str(tmp_path / "none"), **cfg))
    assert without.records[0].image_shapes == () and with_frames.records[0].image_shapes == ((8, 8), (8, 8))
    for a, b in zip(with_frames.records, without.records):
        np.testing.assert_array_equal(a.proprio, b.proprio)
        np.testing.assert_array_equal(a.actions, b.actions)
    np.testing.assert_array_equal(stats_f.proprio.mean, stats_n.proprio.mean)
    assert "images" not in without[0]
    with pytest.raises(DataError, match=r"data/demo_0/obs/agentview_rgb: missing"):
        build_datasets(LiberoDataConfig(data_dir=str(tmp_path / "none"), chunk_size=4, image_size=8))


def test_a_demo_without_its_model_xml_is_refused_by_name(tmp_path):
    write_state_file(tmp_path / FILE, model_file=None)
    with pytest.raises(DataError, match=r"data/demo_0: no 'model_file' attribute"):
        build_datasets(LiberoDataConfig(data_dir=str(tmp_path), observation="state", chunk_size=4))
