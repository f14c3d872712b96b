# Issue 23: trained heads in the real simulator, on this CPU. Scripted demos (>= 50 per task, fresh placements,
# documented modes: docs/anchors.md) -> one privileged-state policy per task x head x seed
# (configs/libero_state.yaml) -> 50 trials per task with OFT's protocol -> docs/results_libero.md.
#   MUJOCO_GL=egl python scripts/record_scripted_demos.py ...        # README "Closed loop in the simulator"
#   python scripts/run_experiment.py --config configs/experiment_libero_closed_loop.yaml --dry-run
#   python scripts/run_experiment.py --config configs/experiment_libero_closed_loop.yaml
# Resumable: trained policies are kept, the harness skips recorded episodes.
name: libero_closed_loop
mode: libero_closed_loop
heads: [l1, euclidean, lie]
seeds: [0, 1, 2]
runs_dir: runs
output_dir: results
docs_path: docs/results_libero.md
parallel_jobs: 2            # training runs side by side, one thread each
closed_loop:
  suite: libero_10
  tasks: [0, 1, 7]
  data_dir: data/libero_scripted/regenerated
  train_config: configs/libero_state.yaml
  trials_per_task: 50
  eval_seeds: [0]
  eval_workers: 2
  comparisons: [[lie, euclidean], [lie, l1], [euclidean, l1]]
