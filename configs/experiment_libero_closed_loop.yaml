# Issue 23: trained heads in the real simulator, on this CPU. Scripted demos (>= 50 per task, fresh placements,
# documented modes: docs/anchors.md) -> one privileged-state policy per task x head x seed
# (configs/libero_state.yaml) -> 50 trials per task with OFT's protocol -> docs/results_libero.md.
#   MUJOCO_GL=egl python scripts/record_scripted_demos.py ...        # README "Closed loop in the simulator"
#   python scripts/run_experiment.py --config configs/experiment_libero_closed_loop.yaml --dry-run
#   python scripts/run_experiment.py --config configs/experiment_libero_closed_loop.yaml
# Resumable: trained policies are kept, the harness skips recorded episodes.
# Order of running, written before any policy was trained (2026-12-21): this machine has 2 cores shared with the
# geometry study, so the grid runs a block at a time, every block with these settings unchanged: first task 0 x
# every head x seed 0 (--set 'closed_loop.only_tasks=[0]' --set 'closed_loop.only_seeds=[0]'), then the other seeds,
# then the other tasks. Until the grid is complete docs/results_libero.md reports the cells that ran and names the rest.
name: libero_closed_loop
mode: libero_closed_loop
heads: [l1, euclidean, lie]
seeds: [0, 1, 2]
runs_dir: runs
output_dir: results
docs_path: docs/results_libero_v1.md   # v1 (4000 steps); the grid going on is v2: experiment_libero_closed_loop_v2.yaml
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
  only_tasks: []            # one block of the grid per command (empty: all); the report stays the whole grid's
  only_seeds: []
