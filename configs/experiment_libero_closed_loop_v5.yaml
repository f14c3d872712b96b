# Issue 23, the closed loop's fifth grid (v5): v4 (configs/experiment_libero_closed_loop_v4.yaml) trained on an
# aggregated dataset, DAgger's: v4's DART demos plus demos whose first steps the v4 policies drove, every state
# labelled by the expert (libero_eval/scripted/takeover.py); the same heads, seeds, training budget, labels' key,
# trials and comparisons, for every head alike. Task 0 only: its drivers are v4's task-0 policies (tasks 1 and 7
# have no v4 policies yet, so no learner whose states could be labelled).
#
# CHANGED AFTER SEEING A RESULT (2026-12-24, stated here before any v5 demo was recorded or policy trained): v4's
# task 0 reached l1 28 / 20%, euclidean 6 / 4%, lie 0 / 8% (seeds 0 / 1), DART at the largest sigma the expert
# tolerates moved no head toward 50%, and the traced failures retry and miss again, in states (a gripper closed
# beside a can, a pushed can) that no perturbation of the expert's own trajectory reaches. DAgger (Ross et al.,
# 2011) labels the learner's own states. One round, declared here:
# * the drivers are v4's seed-0 policies of task 0 of every head, in turn (attempt k: [l1, euclidean, lie][k % 3],
#   results/libero_closed_loop_v4/policies/), so the added states are every head's, not the best one's;
# * a driver executes its chunks open loop (the harness's protocol) for K steps, K = 8 x (1 .. 40) drawn per
#   attempt; then the expert takes over from wherever the world is and must finish the task (kept only on success,
#   so every demo replays through the regenerator);
# * the labels come from the expert whose choices (order, grasp yaws) lie nearest to what the driver executed (one
#   phase machine per combination, all fed the same states): a label never heads for the other mode;
# * 150 such demos (record seed 0; fresh placements, never the evaluation's initial states), merged after v4's 200
#   DART demos: 350 demos, trained on the expert's labels (`expert_actions`).
#   MUJOCO_GL=egl python scripts/record_scripted_demos.py --suite libero_10 --tasks 0 --demos-per-task 150 \
#       --max-attempts 400 --workers 2 --takeover-policy results/libero_closed_loop_v4/policies/t0-l1-seed0 \
#       results/libero_closed_loop_v4/policies/t0-euclidean-seed0 results/libero_closed_loop_v4/policies/t0-lie-seed0 \
#       --out data/libero_scripted_dagger/raw
#   MUJOCO_GL=egl python scripts/regenerate_libero_dataset.py --suite libero_10 --tasks 0 --no-cameras \
#       --raw-dir data/libero_scripted_dagger/raw --target-dir data/libero_scripted_dagger/regenerated
#   python scripts/merge_demo_files.py --suite libero_10 --tasks 0 --sources data/libero_scripted_dart/regenerated \
#       data/libero_scripted_dagger/regenerated --out data/libero_scripted_dagger/aggregated
#   MUJOCO_GL=egl python scripts/run_experiment.py --config configs/experiment_libero_closed_loop_v5.yaml \
#       --set 'closed_loop.only_seeds=[0]'
# Order of blocks: every head x seed 0, then seed 1, then seed 2. v4 stays reported as it ran
# (docs/results_libero_v4.md).
name: libero_closed_loop_v5
mode: libero_closed_loop
heads: [l1, euclidean, lie]
seeds: [0, 1, 2]
runs_dir: runs
output_dir: results
docs_path: docs/results_libero_v5.md
parallel_jobs: 2            # training runs side by side, one thread each
closed_loop:
  suite: libero_10
  tasks: [0]
  data_dir: data/libero_scripted_dagger/aggregated
  train_config: configs/libero_state.yaml
  train_overrides: [optim.max_steps=16000, optim.num_steps_before_decay=12000, data.action_key=expert_actions]
  trials_per_task: 50
  eval_seeds: [0]
  eval_workers: 2
  comparisons: [[lie, euclidean], [lie, l1], [euclidean, l1]]
  only_tasks: []
  only_seeds: []
