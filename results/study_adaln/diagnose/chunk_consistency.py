"""Diagnostic (issue 20): what is wrong with a delta head's samples -- chimeras, scatter or a shared offset, how much
of the offset is a shrinkage and from which sampler step on, and whether the head chooses between its modes or
follows the noisy state (`vla_lie_head/study/mode_choice.py` defines every number).

python results/study_adaln/diagnose/chunk_consistency.py <config> <head> <seed> [--weights FILE] [key=value ...]
python results/study_adaln/diagnose/chunk_consistency.py <config> <head> --no-choice-floor

The second form trains nothing: the head's own sampler (seed 0's settings, as its floor) driven by the best denoiser
linear in the state (`linear_posterior_denoiser`, 1024 truth samples per test scene), i.e. what a network that never
learns to choose between delta's two modes can at best reach (flat geometries only).

Trains the head on ``delta`` with the config's settings (``train_run``, the study's seed-``seed`` run; its weights
saved to ``runs/diagnose/``) or loads ``--weights``, samples the study's test set with the deterministic sampler
(its eval settings and seed, as ``evaluate_policy``) and prints JSON lines: the chunk decomposition (and the truth's,
the reference), one line per sampler step (that step's clean estimates regressed on the mode each final sample is
nearest), one line per sampler level of :func:`trust_weights`.
"""
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

torch.set_num_threads(1)
from vla_lie_head.study.config import load_study_config  # noqa: E402
from vla_lie_head.study.diagnose import trained_policy  # noqa: E402
from vla_lie_head.study.evaluate import TEST_SEED, make_test_set, sample_metrics  # noqa: E402
from vla_lie_head.study.hybrid import inference_levels  # noqa: E402
from vla_lie_head.study.mode_choice import (chunk_decomposition, linear_floor_samples, nearest_mode,  # noqa: E402
                                            slopes, state_twists, trust_weights, twists)
from vla_lie_head.study.runner import effective_configs, head_settings, untrained_policy  # noqa: E402
from vla_lie_head.study.train import sample_chunks, train_run  # noqa: E402


def _rounded(d: dict) -> dict:
    return {k: (round(v, 4) if isinstance(v, float) else _rounded(v) if isinstance(v, dict) else v)
            for k, v in d.items()}


def policy_for(argv: list[str]):
    """(policy, task, eval config, head, seed) from the command line: trained (weights saved) or loaded."""
    weights = None
    if "--weights" in argv:
        i = argv.index("--weights")
        weights, argv = argv[i + 1], argv[:i] + argv[i + 2:]
    if len(argv) < 3 or not argv[2].isdigit():
        sys.exit(f"usage: {sys.argv[0]} <config> <head> <seed> [--weights FILE] [key=value ...] (got {argv})")
    config, head, seed = argv[0], argv[1], int(argv[2])
    if weights:
        policy, task, cfg = trained_policy(1, config, head, seed, weights=weights)
        return policy, task, cfg.eval, head, seed
    cfg = load_study_config(config, argv[3:])
    train, ev, _, _ = effective_configs(cfg, False)
    task = cfg.task_configs.build("delta")
    policy, _ = train_run(task, head, seed, train, head_settings(cfg, "delta"))
    Path("runs/diagnose").mkdir(parents=True, exist_ok=True)
    torch.save(policy.state_dict(), f"runs/diagnose/delta-{head}-seed{seed}.pt")   # for --weights (not committed)
    return policy, task, ev, head, seed


def no_choice_floor(config: str, head: str, bank: int = 1024) -> None:
    cfg = load_study_config(config)
    train, ev, seeds, _ = effective_configs(cfg, False)
    task = cfg.task_configs.build("delta")
    test = make_test_set(task, ev)
    truth = task.sample_truth(test.scenes, bank, np.random.default_rng(TEST_SEED + 77))   # the floors' bank seed
    sh = untrained_policy(cfg, train, seeds[0], task, head)[0].head
    prior = {"prior_bank": sh.prior_bank} if sh.cfg.prior == "marginal" else {}
    x = linear_floor_samples(sh.geometry, sh.schedule, truth, sh.cfg.target, ev.num_samples, prior=prior,
                             num_steps=ev.num_inference_steps, grip=task.grip, seed=TEST_SEED)
    met = sample_metrics(task, test, x)
    print(json.dumps(_rounded({"head": head, "no_choice_floor": True, **{k: met[k] for k in (
        "energy_distance", "coverage", "precision", "mode_weight_error")}})))


def main(argv: list[str]) -> None:
    if "--no-choice-floor" in argv:
        return no_choice_floor(argv[0], argv[1])
    t0 = time.perf_counter()
    policy, task, ev, head, seed = policy_for(argv)
    test = make_test_set(task, ev)
    m, n, geo = ev.num_samples, len(test.scenes), policy.head.geometry
    samples = sample_chunks(policy, test.scenes.obs, m, ev.num_inference_steps, TEST_SEED + seed,
                            sampler="deterministic")
    with torch.no_grad():   # the same trajectories again (same seed), keeping every step's clean estimate
        feats = policy.encoder(torch.as_tensor(np.repeat(test.scenes.obs, m, 0)))
        _, traj = policy.head.sample_states(feats, num_steps=ev.num_inference_steps, return_trajectory=True,
                                            generator=torch.Generator().manual_seed(TEST_SEED + seed),
                                            sampler="deterministic")
    modes = twists(task.mode_centers(test.scenes).centers, task.rot_scale)[:, :, 0]       # (N, 2, 6)
    out = {"head": head, "seed": seed, **chunk_decomposition(twists(samples, task.rot_scale), modes),
           "truth": chunk_decomposition(twists(test.reference, task.rot_scale), modes)}
    met = sample_metrics(task, test, samples)
    out.update({k: met[k] for k in ("precision", "coverage", "energy_distance")})
    out["seconds"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(_rounded(out)), flush=True)
    target, _ = nearest_mode(twists(samples, task.rot_scale).mean(2), modes)
    for k, est in enumerate(traj):
        x = state_twists(geo, est, task.rot_scale).reshape(n, m, -1, 6).mean(2)
        print(json.dumps(_rounded({"head": head, "sampler_step": k, **slopes(x.reshape(-1, 6),
                                                                               target.reshape(-1, 6))})))

    def denoiser_for(obs: np.ndarray):
        with torch.no_grad():
            cond = policy.head.encode(policy.encoder(torch.as_tensor(obs)))
        return lambda x, t: policy.head.denoise(cond, x, t)

    for row in trust_weights(denoiser_for, geo, policy.head.schedule, task,
                             inference_levels(policy.head.schedule, ev.num_inference_steps)):
        print(json.dumps(_rounded({"head": head, "trust": True, **row})))


if __name__ == "__main__":
    main(sys.argv[1:])
