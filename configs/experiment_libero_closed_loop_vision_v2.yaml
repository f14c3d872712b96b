# Issue 23, condition (b), second budget (v2): configs/experiment_libero_closed_loop_vision.yaml (v1) with the
# training budget the issue asks for, "the largest budget that fits about one CPU-hour per training".
#
# CHANGED AFTER SEEING A RESULT (2026-12-24, stated here before any v2 policy was trained): v1 (10000 steps) gave
# l1 0/50 and lie 0/50 on task 0 (docs/results_libero_vision.md), and its trainings took 966 s (l1) and 1074 s
# (lie) with one thread each, side by side on the 2 cores: 0.27-0.30 CPU-hours, not the ~1 CPU-hour that
# configs/libero_vision_tiny.yaml's budget was meant to fill (it was set from ~4.5 steps/s measured on a busy
# machine; unloaded, lie trains at ~9.3 steps/s). v2 trains both heads 32000 steps (lie: ~0.96 CPU-hours at the
# rate measured in v1), the learning-rate decay at 3/4 of the budget as in v1 (step 24000), nothing else changed.
# The budget follows from the measured rate and the issue's hour, not from any head's success (both were 0%).
# v1 stays reported as it ran.
#   MUJOCO_GL=egl python scripts/run_experiment.py --config configs/experiment_libero_closed_loop_vision_v2.yaml
name: libero_closed_loop_vision_v2
mode: libero_closed_loop
heads: [l1, lie]
seeds: [0]
runs_dir: runs
output_dir: results
docs_path: docs/results_libero_vision_v2.md
parallel_jobs: 2
closed_loop:
  suite: libero_10
  tasks: [0]
  data_dir: data/libero_scripted/regenerated
  train_config: configs/libero_vision_tiny.yaml
  train_overrides: [optim.max_steps=32000, optim.num_steps_before_decay=24000]
  trials_per_task: 50
  eval_seeds: [0]
  eval_workers: 2
  # rendered as the demos were (128 px), not at the harness's default 256 px: the policy's frames in training
  eval_resolution: 128
  comparisons: [[lie, l1]]
