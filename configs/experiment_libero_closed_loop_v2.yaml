# Issue 23, the closed loop's second grid (v2): the same demos, tasks, heads, seeds, trials and order of blocks as
# configs/experiment_libero_closed_loop.yaml (v1), with a 4x training budget for every head alike.
#
# CHANGED AFTER SEEING A RESULT (2026-12-21, stated here before any v2 policy was trained): v1's first block
# (task 0 x l1/euclidean/lie x seed 0, 4000 steps = about 18 passes over the 50 demos) gave l1 10%, euclidean 2%,
# lie 0%, and every head's validation action error was still falling at its last step (l1 0.040 -> 0.034,
# euclidean and lie ~25% down over the last 1000 steps; results/libero_closed_loop/learning_curves.png). v2 trains
# every head 16000 steps (about 74 passes), the learning-rate decay at 3/4 of the budget as in v1 (step 12000),
# nothing else changed. The budget was picked as the largest that keeps a block of three policies near one hour
# of wall time on this 2-core machine (measured v1 cost x 4: l1 ~9.5 min, score heads ~33 min each), not from
# any head's success. v1's block stays reported as it ran (docs/results_libero_v1.md).
#   MUJOCO_GL=egl python scripts/run_experiment.py --config configs/experiment_libero_closed_loop_v2.yaml \
#       --set 'closed_loop.only_tasks=[0]' --set 'closed_loop.only_seeds=[0]'
# Order of blocks (unchanged from v1): task 0 x every head x seed 0, then the other seeds, then the other tasks.
name: libero_closed_loop_v2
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
  train_overrides: [optim.max_steps=16000, optim.num_steps_before_decay=12000]
  trials_per_task: 50
  eval_seeds: [0]
  eval_workers: 2
  comparisons: [[lie, euclidean], [lie, l1], [euclidean, l1]]
  only_tasks: []
  only_seeds: []
