# Issue 23, v2's trained policies evaluated again with one sampler seed per episode instead of one per chunk
# (libero_eval.protocol.NOISE_SEEDINGS); nothing is retrained (same name, same runs/), the episodes and the report
# go to results/libero_closed_loop_v2/{episodes,report}-noise-episode/, the document to docs/results_libero_noise_episode.md.
#
# ADDED AFTER SEEING A RESULT (2026-12-21, before any episode of this variant ran): in v2's first block the score
# heads' validation error came close to l1's (euclidean 0.036, lie 0.041, l1 0.032) but their success stayed below
# l1's. At the first state of the training demos, 32 independently seeded chunks of the euclidean and lie policies
# split between two directions (~-105 and ~+135 degrees in the table plane: the two cans, the demonstrator's
# "which object first" mode), where l1 answers one direction. Sampled afresh at every chunk, a faithful sampler can
# change its mind every 8 steps, which no demonstration does; with one seed per episode the same noise picks the
# mode at every call. l1 is deterministic: its episodes are the same under either seeding.
#   MUJOCO_GL=egl python scripts/run_experiment.py --config configs/experiment_libero_closed_loop_v2_noise_episode.yaml \
#       --set 'closed_loop.only_tasks=[0]' --set 'closed_loop.only_seeds=[0]'
name: libero_closed_loop_v2
mode: libero_closed_loop
heads: [l1, euclidean, lie]
seeds: [0, 1, 2]
runs_dir: runs
output_dir: results
docs_path: docs/results_libero_noise_episode.md
parallel_jobs: 2
closed_loop:
  suite: libero_10
  tasks: [0, 1, 7]
  data_dir: data/libero_scripted/regenerated
  train_config: configs/libero_state.yaml
  train_overrides: [optim.max_steps=16000, optim.num_steps_before_decay=12000]
  trials_per_task: 50
  eval_seeds: [0]
  eval_workers: 2
  comparisons: [[lie, euclidean], [lie, l1], [euclidean, l1]]
  only_tasks: []
  only_seeds: []
  noise_seeding: episode
  exploratory: true         # added after seeing results: the document says so over its head comparisons
