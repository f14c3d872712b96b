"""The processor: each conversion equals the code it replaced (bit for bit), the two halves agree with
the data pipeline, and the conversions that have an inverse round-trip."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from libero_eval.oft_image import oft_preprocess
from libero_eval.oft_policy import OFTProcessor, normalize_proprio_oft
from vla_lie_head.data.transforms import AugmentConfig, augment_images, center_crop_resize, to_channels_first
from vla_lie_head.normalization import DimensionStatistics, normalize_bounds_q99, unnormalize_bounds_q99
from vla_lie_head.processor import (
    CAMERA_KEYS,
    PolicyProcessor,
    env_actions,
    observation_to_model_input,
    proprio_from_obs,
    upright,
)


def _raw_obs(seed: int = 0, size: int = 64) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=4)
    return {
        "agentview_image": rng.integers(0, 256, (size, size, 3), dtype=np.uint8),
        "robot0_eye_in_hand_image": rng.integers(0, 256, (size, size, 3), dtype=np.uint8),
        "robot0_eef_pos": rng.normal(size=3),
        "robot0_eef_quat": q / np.linalg.norm(q),
        "robot0_gripper_qpos": rng.uniform(-0.04, 0.04, size=2),
    }


def test_upright_is_the_half_turn_and_its_own_inverse():
    frame = _raw_obs()["agentview_image"]
    out = upright(frame)
    assert out.flags["C_CONTIGUOUS"] and np.array_equal(out, frame[::-1, ::-1])
    assert np.array_equal(upright(out), frame)
    batch = np.stack([frame, frame[:, ::-1]])
    assert np.array_equal(upright(batch), batch[:, ::-1, ::-1])  # leading axes are kept


def test_observation_equals_the_harness_formula_it_replaced():
    from libero_eval.protocol import eef_axis_angle, observation_to_policy_input

    obs = _raw_obs(3)
    out = observation_to_model_input(obs)
    old_images = np.stack([np.ascontiguousarray(obs[k][::-1, ::-1]) for k in CAMERA_KEYS])
    old_proprio = np.concatenate([obs["robot0_eef_pos"], eef_axis_angle(obs["robot0_eef_quat"]),
                                  obs["robot0_gripper_qpos"]]).astype(np.float32)
    assert out["images"].dtype == np.uint8 and np.array_equal(out["images"], old_images)
    assert out["proprio"].dtype == np.float32 and np.array_equal(out["proprio"], old_proprio)
    assert np.array_equal(proprio_from_obs(obs, "shortest")[:3], old_proprio[:3])
    same = observation_to_policy_input(obs)  # the harness's name is the processor's function
    assert all(np.array_equal(same[k], out[k]) for k in out)


def test_env_actions_gripper_conventions():
    chunk = np.array([[[0.1, -0.2, 0.3, 0.0, 0.5, -0.5, 0.7], [0, 0, 0, 0, 0, 0, -0.2]]], dtype=np.float32)
    out = env_actions(chunk)
    assert out.dtype == np.float64 and np.array_equal(out[..., :6], chunk[..., :6].astype(np.float64))
    assert out[0, :, 6].tolist() == [1.0, -1.0]
    oft = env_actions(np.array([[0, 0, 0, 0, 0, 0, 0.9], [0, 0, 0, 0, 0, 0, 0.1]]), "oft")  # 1 = open in OFT
    assert oft[:, 6].tolist() == [-1.0, 1.0]
    # binarized LIBERO actions are a fixed point
    assert np.array_equal(env_actions(out), out)
    with pytest.raises(ValueError, match="gripper_convention 'x'"):
        env_actions(chunk, "x")
    with pytest.raises(ValueError, match="last dimension 7"):
        env_actions(np.zeros((2, 6)))


@pytest.mark.parametrize("crop_area", [0.9, 1.0])
def test_model_images_equal_the_policy_code_they_replaced(crop_area):
    rng = np.random.default_rng(1)
    images = rng.integers(0, 256, (3, 2, 64, 64, 3), dtype=np.uint8)
    out = PolicyProcessor(image_size=56, crop_area=crop_area).model_images(images)
    x = torch.from_numpy(images).permute(0, 1, 4, 2, 3).reshape(6, 3, 64, 64)
    old = center_crop_resize(x, 56, crop_area=crop_area).reshape(3, 2, 3, 56, 56)
    assert out.dtype == torch.uint8 and torch.equal(out, old)


def test_training_and_inference_see_the_same_pixels_for_the_same_frame():
    """A demo frame through the dataset's side equals the same camera frame through the policy's side."""
    obs = _raw_obs(5, size=80)
    proc = PolicyProcessor(image_size=56, crop_area=0.9)
    stored = [obs[k] for k in CAMERA_KEYS]  # HDF5 holds the frames as rendered (upside down)
    train_side = proc.sample_images([to_channels_first(upright(f)) for f in stored])
    eval_side = proc.model_images(observation_to_model_input(obs)["images"][None])[0]
    assert torch.equal(train_side, eval_side)


def test_sample_images_with_augmentation_equal_the_dataset_code_they_replaced():
    frames = [to_channels_first(upright(f)) for f in (_raw_obs(7)["agentview_image"], _raw_obs(8)["agentview_image"])]
    aug = AugmentConfig()
    out = PolicyProcessor(image_size=48, augmentation=aug).sample_images(frames, torch.Generator().manual_seed(11))
    g = torch.Generator().manual_seed(11)
    old = torch.cat([augment_images(f[None], 48, aug, g) for f in frames])
    assert torch.equal(out, old)


def test_proprio_normalization_is_bounds_q99_and_round_trips():
    rng = np.random.default_rng(2)
    stats = DimensionStatistics.from_samples(rng.normal(size=(300, 8)))
    x = torch.as_tensor(rng.normal(size=(4, 8)) * 0.3, dtype=torch.float32)
    y = PolicyProcessor().normalize_proprio(x, stats)
    assert torch.equal(y, normalize_bounds_q99(x, stats))
    inside = (y.abs() < 1).all(-1)  # values clipped at the bounds cannot come back
    back = unnormalize_bounds_q99(y, stats)
    torch.testing.assert_close(back[inside], x[inside], atol=1e-5, rtol=0)


def test_the_oft_processor_is_oft_s_pipeline():
    pytest.importorskip("simplejpeg")  # OFT's JPEG decode (the libero extra)
    rng = np.random.default_rng(3)
    images = rng.integers(0, 256, (1, 2, 256, 256, 3), dtype=np.uint8)
    proc = OFTProcessor()
    out = proc.model_images(images)
    assert out.shape == (1, 2, 3, 224, 224) and proc.gripper_convention == "oft"
    for j in range(2):
        assert np.array_equal(out[0, j].permute(1, 2, 0).numpy(), oft_preprocess(images[0, j]))
    stats = DimensionStatistics.from_samples(rng.normal(size=(100, 8)))
    p = torch.as_tensor(rng.normal(size=(2, 8)), dtype=torch.float32)
    assert torch.equal(proc.normalize_proprio(p, stats), normalize_proprio_oft(p, stats))


def test_bad_inputs_are_named():
    with pytest.raises(ValueError, match=r"crop_area must be in \(0, 1\]"):
        PolicyProcessor(crop_area=0.0)
    with pytest.raises(ValueError, match=r"expected uint8 \(B, N, H, W, 3\)"):
        PolicyProcessor().model_images(np.zeros((1, 2, 3, 8, 8), dtype=np.uint8))
