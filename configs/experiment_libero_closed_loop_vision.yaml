# Issue 23, condition (b): the tiny VLA on the rendered frames of the same demos (configs/libero_vision_tiny.yaml),
# ~1 CPU-hour per training, evaluated like condition (a) (configs/experiment_libero_closed_loop.yaml) but with
# the cameras rendered (the policy needs images). Its learning curves and success: docs/results_libero_vision.md.
name: libero_closed_loop_vision
mode: libero_closed_loop
heads: [l1, lie]
seeds: [0]
runs_dir: runs
output_dir: results
docs_path: docs/results_libero_vision.md
parallel_jobs: 2
closed_loop:
  suite: libero_10
  tasks: [0]
  data_dir: data/libero_scripted/regenerated
  train_config: configs/libero_vision_tiny.yaml
  trials_per_task: 50
  eval_seeds: [0]
  eval_workers: 2
  # rendered as the demos were (128 px), not at the harness's default 256 px: the policy's frames in training
  eval_resolution: 128
  comparisons: [[lie, l1]]
