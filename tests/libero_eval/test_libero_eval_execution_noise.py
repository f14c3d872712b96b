"""DART execution noise: what is executed is perturbed, held per chunk, reproducible; what is taught is not."""

import numpy as np
import pytest

from libero_eval.scripted.execution_noise import MOTION_DIMS, ExecutionNoise
from libero_eval.scripted.record import RecordConfig, attempt_identity
from libero_eval.suites import TaskInfo


def _executed(noise: ExecutionNoise, labels: np.ndarray, attempt: int = 0) -> np.ndarray:
    sampler = noise.sampler(0, "libero_10", 0, attempt)
    return np.stack([sampler.executed(a, t) for t, a in enumerate(labels)])


def test_the_perturbation_is_held_per_chunk_leaves_the_gripper_and_the_label_alone():
    labels = np.zeros((24, 7), dtype=np.float32)
    labels[:, -1] = np.where(np.arange(24) < 10, -1.0, 1.0)
    before = labels.copy()
    executed = _executed(ExecutionNoise(0.2, hold=8), labels)
    np.testing.assert_array_equal(labels, before)  # the label is never modified
    np.testing.assert_array_equal(executed[:, -1], labels[:, -1])  # the gripper command is the expert's
    noise = executed[:, :MOTION_DIMS] - labels[:, :MOTION_DIMS]
    blocks = noise.reshape(3, 8, MOTION_DIMS)
    np.testing.assert_array_equal(blocks, np.repeat(blocks[:, :1], 8, axis=1))  # constant within a chunk
    assert np.all(np.abs(blocks[0, 0] - blocks[1, 0]) > 0)  # a fresh draw for each chunk
    assert executed.dtype == labels.dtype


def test_the_noise_has_its_sigma_and_is_clipped_to_the_controller_range():
    labels = np.zeros((8000, 7))
    noise = _executed(ExecutionNoise(0.3, hold=1), labels)[:, :MOTION_DIMS]
    assert abs(noise.std() - 0.3) < 0.01 and abs(noise.mean()) < 0.01
    edge = np.full((64, 7), 0.95)
    out = _executed(ExecutionNoise(0.3, hold=1), edge)
    assert out[:, :MOTION_DIMS].max() <= 1.0 and out[:, :MOTION_DIMS].max() == 1.0


def test_an_attempts_noise_is_a_pure_function_of_seed_task_and_index_and_zero_is_no_noise():
    labels = np.random.default_rng(0).uniform(-0.5, 0.5, (16, 7))
    noise = ExecutionNoise(0.2)
    np.testing.assert_array_equal(_executed(noise, labels, 3), _executed(noise, labels, 3))
    assert not np.array_equal(_executed(noise, labels, 3), _executed(noise, labels, 4))
    np.testing.assert_array_equal(_executed(ExecutionNoise(0.0), labels), labels)
    assert not ExecutionNoise(0.0).active and ExecutionNoise(0.1).active


@pytest.mark.parametrize("kw, field", [({"sigma": -0.1}, "sigma"), ({"sigma": float("nan")}, "sigma"),
                                       ({"sigma": 0.1, "hold": 0}, "hold")])
def test_bad_noise_settings_are_refused_by_name(kw, field):
    with pytest.raises(ValueError, match=f"ExecutionNoise.{field}"):
        ExecutionNoise(**kw)
    with pytest.raises(ValueError, match=f"ExecutionNoise.{field}"):
        RecordConfig("libero_10", (0,), "out", execution_noise=kw["sigma"], noise_hold=kw.get("hold", 8))


def test_a_noisy_recording_has_another_identity_and_a_noiseless_one_keeps_its_old_identity():
    task = TaskInfo(suite="libero_10", task_id=0, name="T", language="t", bddl_file="b.bddl", num_init_states=50)
    plain = attempt_identity(task, RecordConfig("libero_10", (0,), "out"))
    assert "execution_noise" not in plain  # the stores and files of recordings made before the option still match
    noisy = attempt_identity(task, RecordConfig("libero_10", (0,), "out", execution_noise=0.2))
    assert noisy["execution_noise"] == {"sigma": 0.2, "hold": 8} and noisy != plain
