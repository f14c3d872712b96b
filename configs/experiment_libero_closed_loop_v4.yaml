# Issue 23, the closed loop's fourth grid (v4): v3 (configs/experiment_libero_closed_loop_v3.yaml) with its demos
# recorded under DART execution noise and the policies trained on the expert's clean actions, for every head
# alike; the same tasks, heads, seeds, demo count, training budget, trials and order of blocks.
#
# CHANGED AFTER SEEING A RESULT (2026-12-24, stated here before any v4 demo was recorded or policy trained): v3's
# task 0 (200 demos) reached l1 18-26%, euclidean 6-10%, lie 2%. Watching v3's t0-l1-seed0 fail (trials 0, 1 and
# nine more, traced through the privileged state) shows one pattern: the gripper closes beside or above the can
# (it is pushed, not lifted), then the policy lifts the empty gripper, carries it to the basket and hovers there
# until the step limit. The scripted expert retries a grasp that missed, but it rarely misses, so the demos hold
# almost no state after a miss and no correction from an off-centre approach: the classic covariate shift of
# behaviour cloning. v4 takes the standard remedy that changes one thing, DART (Laskey et al., 2017;
# libero_eval/scripted/execution_noise.py): the recorder executes the expert's action plus Gaussian noise on the
# six motion dimensions, held for 8 steps (OFT's open-loop chunk), and stores the executed actions (`actions`, so
# the replay reproduces the states) beside the expert's clean action at each state (`expert_actions`), which the
# policies learn (`data.action_key=expert_actions`). No perturbation is ever taught.
#
# THE NOISE LEVEL, BY A RULE FIXED BEFORE THE PILOT RAN: sigma is the largest of {0.1, 0.2, 0.3} action units
# (0.05 m / 0.5 rad per unit) at which the noisy expert still succeeds in >= 90% of task 0's attempts 0-19 (so that
# the kept demos are not a filtered few), the same sigma for every task. Pilot (record seed 0, task 0, 20 attempts
# each; results/libero_closed_loop_v4/noise_pilot.json): sigma 0.1: 18/20, 0.2: 5/20, 0.3: 0/20 (noiseless: 200 of
# 202). Chosen: sigma = 0.1 (5 mm and 0.05 rad per step, held 8 steps). The pilot trained nothing and read no
# head's result. (That a 1 cm held offset already breaks the expert's grasp 3 times in 4 says how little room the
# grasp leaves, which is itself a reason the learned policies miss.)
#   MUJOCO_GL=egl python scripts/record_scripted_demos.py --suite libero_10 --tasks 0 1 7 \
#       --demos-per-task 200 --workers 2 --execution-noise 0.1 --noise-hold 8 --out data/libero_scripted_dart/raw
#   MUJOCO_GL=egl python scripts/regenerate_libero_dataset.py --suite libero_10 --tasks 0 1 7 --no-cameras \
#       --raw-dir data/libero_scripted_dart/raw --target-dir data/libero_scripted_dart/regenerated
#   MUJOCO_GL=egl python scripts/run_experiment.py --config configs/experiment_libero_closed_loop_v4.yaml \
#       --set 'closed_loop.only_tasks=[0]' --set 'closed_loop.only_seeds=[0]'
# Order of blocks (v3's): task 0 x every head x seed 0, then the other seeds, then the other tasks.
# v3 stays reported as it ran (docs/results_libero_v3.md).
name: libero_closed_loop_v4
mode: libero_closed_loop
heads: [l1, euclidean, lie]
seeds: [0, 1, 2]
runs_dir: runs
output_dir: results
docs_path: docs/results_libero_v4.md
parallel_jobs: 2            # training runs side by side, one thread each
closed_loop:
  suite: libero_10
  tasks: [0, 1, 7]
  data_dir: data/libero_scripted_dart/regenerated
  train_config: configs/libero_state.yaml
  train_overrides: [optim.max_steps=16000, optim.num_steps_before_decay=12000, data.action_key=expert_actions]
  trials_per_task: 50
  eval_seeds: [0]
  eval_workers: 2
  comparisons: [[lie, euclidean], [lie, l1], [euclidean, l1]]
  only_tasks: []
  only_seeds: []
