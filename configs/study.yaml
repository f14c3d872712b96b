# The geometry study (issue 9): tasks with a known true chunk distribution, every head scored against the truth.
# `python scripts/run_experiment.py` runs it (configs/experiment_cpu.yaml points here); `--quick` in about 3 minutes.
# Settings were fixed before any head-vs-head result was looked at (see README, "The geometry study's tasks").
name: geometry_study
tasks: [delta, keypose, chunk]
heads: [l1, euclidean, lie, so3xr3, rotmat9, rot6d]   # heads missing from the registry are skipped and noted
seeds: [0, 1, 2, 3, 4]                                # training seeds: the replicates
parallel_jobs: 2                                      # one process per core, one thread each
runs_dir: runs/study
output_dir: results/study
docs_path: docs/results.md
alpha: 0.05
train:
  # 2000 steps (was 1000 in results/study_1000steps/): chosen from a 1-seed pilot before this run (docs/results.md,
  # settings history); the most the issue's 45-min limit on 2 cores allows. The same for every head and task.
  steps: 2000
  batch_size: 128
  lr: 0.002
  decay_start: 0.5
  final_lr_fraction: 0.05
  eval_every: 100
  val_scenes: 32
  val_truth: 32
  val_samples: 16
  pool_scenes: 16384
  num_inference_steps: 10
  encoder: {hidden_dim: 128, num_layers: 2, feature_dim: 64}
eval:
  test_scenes: 64
  test_truth: 32
  num_samples: 24
  num_inference_steps: 10
  cost_repeats: 10
  closed_loop_episodes: 64
  integrator: {max_rot_step: 1.5, max_trans_step: 1.0, max_chunks: 3, success_m: 0.01, success_deg: 3.0}
head_settings:
  l1: {hidden_dim: 128}
  # one recipe for every score head (the project's CPU recipe: sigma_min 0.02, lambda_pos 10), so they differ
  # only in geometry; sigma_max is the VE prior's scale and must cover the task's states (about their diameter):
  score: {width: 64, num_layers: 2, num_attention_heads: 2, noise_embedding_dim: 32, gripper_hidden_dim: 64,
          sigma_min: 0.02, lambda_pos: 10.0, sampler: deterministic, num_inference_steps: 10}
  # sigma_max = 1 for every task (rotation noise of norm sqrt(3) sigma stays mostly below pi, where
  # z -> exp(sigma z) is one-to-one, so the noise is identifiable for the group geometries); the data prior (the
  # Gaussian of the marginal at t = 1 from the exact state statistics) covers the states instead of a huge sigma.
  # The first run (results/study_first_run/) used sigma_max 2 / 2 pi with the standard prior and 300 steps.
  score_delta: {sigma_max: 1.0, prior: data}
  score_keypose: {sigma_max: 1.0, prior: data}
  score_chunk: {sigma_max: 1.0, prior: data}
quick:                                                # CI: every task and head, 2 seeds, a few steps
  seeds: [0, 1]
  train_overrides: {steps: 20, eval_every: 10, val_scenes: 8, val_samples: 4, pool_scenes: 1024}
  eval_overrides: {test_scenes: 8, test_truth: 8, num_samples: 8, cost_repeats: 2, closed_loop_episodes: 8}
report_notes:   # how the committed runs went (shown in docs/results.md)
  - "All 90 runs (3 tasks x 6 heads x 5 training seeds) ran in one invocation of `python scripts/run_experiment.py` in 18.0 min of wall time on 2 CPU cores (nearly idle machine), with the settings of configs/study.yaml."
  - "NOT at a plateau: the validation energy distance still fell over the last quarter of training for most heads (the 'val. change' column: -4% to -8% on delta, -29% for euclidean on keypose; validation_curves.png). The verdicts compare heads at an equal budget of 1000 steps, not converged heads; a longer run is the next step."
  - "Unexplained, to investigate before trusting any delta verdict: on delta every score head's samples are farther from the true support (precision D ~0.6) than l1's single chunk (0.18), and hit almost no mode (coverage ~0.01), although their energy distance is lower than l1's."
  - "The first full run (300 steps, standard prior, sigma_max 2 / 2 pi) is kept in results/study_first_run/ with its report; see the settings paragraph above for why it was superseded."
  - "Conditioning (b), the tiny VLA backbone end to end, was not rerun for this study: configs/experiment_vla.yaml, its last results in docs/results_vla.md (scored against held-out demonstrations, not the truth)."
