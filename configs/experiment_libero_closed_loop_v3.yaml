# Issue 23, the closed loop's third grid (v3): v2 (configs/experiment_libero_closed_loop_v2.yaml) with four times the
# demonstrations per task, for every head alike; the same tasks, heads, seeds, training budget, trials and order.
#
# CHANGED AFTER SEEING A RESULT (2026-12-24, stated here before any v3 demo was recorded or policy trained): v2's
# complete grid (27 policies, docs/results_libero.md) reached at most 22% success on any cell (pooled: l1 8.2%,
# euclidean 2.7%, lie 1.1%), far from the issue's >= 50%, while every policy's held-out action error was small
# (0.03-0.04 raw units) and many failures were half-done tasks (results/libero_closed_loop_v2/goal_progress/): the
# policies imitate the demos' states well and fail on the states a closed loop drifts into. The standard remedy in
# behaviour cloning is more coverage of those states; v3 takes the cheapest form of it that changes one thing:
# 200 demos per task instead of 50, recorded by the same scripted expert with the same record seed (attempt k is a
# pure function of (seed, task, k), so v2's 50 demos are v3's first 50), regenerated the same way but without
# cameras (condition (a) reads no frame; `--no-cameras`, whose states, actions and proprio equal the rendered
# regeneration's exactly: tests/data). The training budget stays v2's 16000 steps (now ~18 passes over the data
# instead of ~74), so the compute per policy is unchanged. Not chosen from any head's success: the demo count is
# the one a block of recording + regeneration fits in about 40 minutes of this 2-core machine per task.
# v2 stays reported as it ran (docs/results_libero.md). The primary analysis is v2's, unchanged.
#   MUJOCO_GL=egl python scripts/record_scripted_demos.py --suite libero_10 --tasks 0 1 7 \
#       --demos-per-task 200 --workers 2 --out data/libero_scripted_200/raw
#   MUJOCO_GL=egl python scripts/regenerate_libero_dataset.py --suite libero_10 --tasks 0 1 7 --no-cameras \
#       --raw-dir data/libero_scripted_200/raw --target-dir data/libero_scripted_200/regenerated
#   MUJOCO_GL=egl python scripts/run_experiment.py --config configs/experiment_libero_closed_loop_v3.yaml \
#       --set 'closed_loop.only_tasks=[0]' --set 'closed_loop.only_seeds=[0]'
# Order of blocks (v2's): task 0 x every head x seed 0, then the other seeds, then the other tasks.
name: libero_closed_loop_v3
mode: libero_closed_loop
heads: [l1, euclidean, lie]
seeds: [0, 1, 2]
runs_dir: runs
output_dir: results
docs_path: docs/results_libero_v3.md
parallel_jobs: 2            # training runs side by side, one thread each
closed_loop:
  suite: libero_10
  tasks: [0, 1, 7]
  data_dir: data/libero_scripted_200/regenerated
  train_config: configs/libero_state.yaml
  train_overrides: [optim.max_steps=16000, optim.num_steps_before_decay=12000]
  trials_per_task: 50
  eval_seeds: [0]
  eval_workers: 2
  comparisons: [[lie, euclidean], [lie, l1], [euclidean, l1]]
  only_tasks: []
  only_seeds: []
