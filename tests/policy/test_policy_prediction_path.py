"""One prediction path: the harness's ``predict_action_chunk``, training's validation and the experiment all
reach ``VLAPolicy.predict_chunk``, and it gives exactly what the loops it replaced gave."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vla_lie_head.training.validation import VAL_NOISE_SEED, validation_seeds

from .test_policy import _obs, _policy


def _old_validation_loop(policy, batch, num_steps, seed):
    """training/validation.py's own loop before the change (encode, then the head with one generator a sample)."""
    dev = policy.device
    features = policy.encode(batch["images"].to(dev), batch["proprio"].to(dev), list(batch["instruction"]))
    gens = [torch.Generator(device=dev).manual_seed(seed + VAL_NOISE_SEED + int(i)) for i in batch["index"].tolist()]
    return policy.head.predict(features, num_steps=num_steps, generator=gens)


@pytest.mark.parametrize("head", ["l1", "lie", "euclidean"])
def test_the_harness_and_a_training_batch_give_the_same_chunks(head):
    policy = _policy(head)
    obs = _obs(3)
    chunk = policy.predict_action_chunk(obs)
    batch = {"images": policy.processor.model_images(obs["images"]), "proprio": torch.as_tensor(obs["proprio"]),
             "instruction": obs["instruction"]}
    same = policy.predict_batch(batch, seeds=obs["noise_seed"])
    np.testing.assert_array_equal(same.numpy(), chunk)


@pytest.mark.parametrize("head", ["l1", "lie"])
def test_validation_predictions_equal_the_old_loop(head):
    policy = _policy(head).eval()
    obs = _obs(2, seed=4)
    batch = {"images": policy.processor.model_images(obs["images"]), "proprio": torch.as_tensor(obs["proprio"]),
             "instruction": obs["instruction"], "index": torch.tensor([5, 17])}
    with torch.no_grad():
        old = _old_validation_loop(policy, batch, 3 if head != "l1" else None, seed=7)
    new = policy.predict_batch(batch, num_steps=3 if head != "l1" else None, seeds=validation_seeds(batch, 7))
    assert torch.equal(new, old)
    assert validation_seeds(batch, 7) == [7 + VAL_NOISE_SEED + 5, 7 + VAL_NOISE_SEED + 17]


def test_predict_chunk_keeps_the_mode_and_checks_model_images():
    policy = _policy("lie").train()
    obs = _obs(2)
    images = policy.processor.model_images(obs["images"])
    out, traj = policy.predict_chunk(images, obs["proprio"], obs["instruction"], num_steps=2, seeds=[1, 2],
                                     return_trajectory=True)
    assert out.shape == (2, 8, 7) and len(traj) == 2 and policy.training
    with pytest.raises(ValueError, match=r"batch\['images'\]: expected shape \(B=2, N=2, 3, 56, 56\)"):
        policy.predict_chunk(images[..., :40], obs["proprio"], obs["instruction"])
    with pytest.raises(ValueError, match="expected 2 seeds"):
        policy.predict_chunk(images, obs["proprio"], obs["instruction"], seeds=[1])


def test_prediction_is_in_eval_mode_and_an_eval_policy_is_not_switched(monkeypatch):
    """A training-mode policy predicts as in eval mode and gets its mode back; an all-eval policy (a served
    one) is not walked by eval()/train() at all (they cost 2.4 ms a call); a half-eval one is put in eval."""
    policy = _policy("l1").train()
    obs = _obs(2, seed=3)
    from_training = policy.predict_action_chunk(obs)
    assert all(m.training for m in policy.modules())
    policy.eval()
    switches: list[bool] = []
    real_train = type(policy).train
    monkeypatch.setattr(policy, "train", lambda mode=True: switches.append(mode) or real_train(policy, mode))
    from_eval = policy.predict_action_chunk(obs)
    assert switches == [] and not any(m.training for m in policy.modules())
    np.testing.assert_array_equal(from_eval, from_training)
    policy.head.train()  # one part left in training mode: the whole policy predicts in eval mode
    np.testing.assert_array_equal(policy.predict_action_chunk(obs), from_training)
    assert switches == [False, False] and not any(m.training for m in policy.modules())
