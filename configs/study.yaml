# The geometry study, fair by construction (issue 20): tasks with a known true chunk distribution, every head
# scored against the truth with each geometry's floor beside it, and a pre-registered primary analysis.
# `python scripts/run_experiment.py` runs it (configs/experiment_cpu.yaml points here); `--quick` in a few minutes.
name: geometry_study
tasks: [delta, keypose, chunk]
heads: [l1, euclidean, lie, so3xr3, rotmat9, rot6d]   # heads missing from the registry are skipped and noted
seeds: [0, 1, 2, 3, 4]                                # training seeds: the replicates
parallel_jobs: 2                                      # one process per core, one thread each
runs_dir: runs/study_fair
output_dir: results/study_fair                    # issue 9's study (its own settings): results/study/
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
  # pass_observation: the standardized observation reaches every head beside the MLP's features (issue 20: the
  # MLP alone let a linear probe recover delta's modes only to 0.10 rad / 0.12 units, the heads' bottleneck)
  encoder: {hidden_dim: 128, num_layers: 2, feature_dim: 64, pass_observation: true}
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
  # one recipe for every score head (sigma_min 0.02, lambda_pos 10), so they differ only in geometry. Issue 20:
  # every denoiser sees a continuous one-to-one embedding of its noisy state (ActionGeometry.embed: the group
  # element [vec R_t, p_t] for lie / so3xr3 instead of principal-log coordinates that jump at the cut; the
  # additively noised state itself for the flat geometries) and no preconditioning skip (a flat posterior in
  # state coordinates would differ between geometries); L_pos compares the executed position p for every one.
  score: {width: 64, num_layers: 2, num_attention_heads: 2, noise_embedding_dim: 32, gripper_hidden_dim: 64,
          sigma_min: 0.02, lambda_pos: 10.0, sampler: deterministic, num_inference_steps: 10,
          denoiser_input: embedding, precondition: false, pos_loss_coordinates: executed}
# sigma_max and the prior of every score head by one rule, stated before any run, the same for every task
# (vla_lie_head/study/sampler_rule.py): sigma_max = 3 x the largest std of the geometry's own training states,
# capped for the SO(3)-noised geometries (lie, so3xr3) at pi / chi_3^-1(0.99) = 0.933, where z -> exp(s z)
# stays one-to-one for 99% of the noise; the prior is the geometry's exact t = 1 marginal (training states
# noised by the geometry's own map).
sampler_rule: {data_stds: 3.0, group_coverage: 0.99, prior: marginal}
# The pre-registered analysis (issue 20; written before the final runs): one primary metric per task, these
# comparisons, Welch's t-test on the training-seed values, Holm over all of them together (3 tasks x 3 = 9
# tests). best_group / best_flat: the family's head with the lowest mean final *validation* energy distance.
# Every other number in the report is exploratory.
analysis:
  primary_metric: energy_distance
  comparisons: [[lie, euclidean], [lie, so3xr3], [best_group, best_flat]]
  group_geometries: [lie, so3xr3]
  flat_geometries: [euclidean, rotmat9, rot6d]
# The ablation that explains issue 9's numbers (item 6): input x L_pos coordinates for lie and so3xr3 on the pose
# tasks, 3 seeds; "principal_log" = issue 9's input (the standardized principal-log state with its flat skip).
# so3xr3's state translation is the executed position, so its L_pos variants coincide: it runs one of each input.
ablation:
  tasks: [keypose, chunk]
  heads: [lie, so3xr3]
  seeds: [0, 1, 2]
  variants:
    principal_log-state: {denoiser_input: state, precondition: true, pos_loss_coordinates: state}
    principal_log-executed: {denoiser_input: state, precondition: true, pos_loss_coordinates: executed}
    continuous-state: {denoiser_input: embedding, precondition: false, pos_loss_coordinates: state}
    continuous-executed: {}
  variant_heads: {principal_log-executed: [lie], continuous-state: [lie]}
  same_as_study: continuous-executed
floor_bank: 256       # truth samples per test observation behind every floor (vla_lie_head/study/floors.py)
quick:                                                # CI: every task and head, 2 seeds, a few steps
  seeds: [0, 1]
  train_overrides: {steps: 20, eval_every: 10, val_scenes: 8, val_samples: 4, pool_scenes: 1024}
  eval_overrides: {test_scenes: 8, test_truth: 8, num_samples: 8, cost_repeats: 2, closed_loop_episodes: 8}
report_notes:   # how the committed runs went (shown in docs/results.md)
  - "WHAT THIS REPORT IS: the complete run at the budget of configs/study.yaml (2000 steps): all 90 runs (3 tasks x 6 heads x 5 training seeds). `python scripts/run_experiment.py` ran seeds 0-3 (and delta l1 seed 4) from 08:54 to 09:52 (57.7 min) on 2 cores shared with three other sessions, which the kernel schedules as equals whatever the nice level (sched_autogroup), was stopped there, and the same command resumed it for the remaining 17 runs (12.7 min, 09:59-10:12, beside a test run); the report above was written by that resumed invocation from all 90 stored runs. The runs summed 5216 CPU-seconds, i.e. about 44 min on 2 idle cores if both job slots stay busy (not measured on an idle machine; the issue limit is 45 min). The complete 5-seed run at 1000 steps is kept in results/study_1000steps/ (its report summary.md regenerated from its stored runs with the exact-denoiser row: `python scripts/run_experiment.py --set study.report_only=true --set study.output_dir=results/study_1000steps --set study.train.steps=1000 --set study.train.eval_every=50 --set study.docs_path=null`)."
  - "BUDGET, NOT A PLATEAU: the budget check (results/budget_check.md: `python -m vla_lie_head.study.budget results/study_1000steps results/study`) compares the 2000-step runs with the 1000-step seed spread: 64 of 78 head-metric pairs (5 seeds at each budget) moved by more than 2 seed stds of the 1000-step spread (delta 12 of 24, keypose 23 of 24, chunk 29 of 30), nearly all toward the truth. Energy distance, 1000 -> 2000 steps (means of 5 seeds): keypose euclidean 0.332 -> 0.213, lie 0.35 -> 0.28, so3xr3 0.219 -> 0.193, rot6d 0.212 -> 0.184, rotmat9 0.169 -> 0.16; chunk euclidean 0.67 -> 0.554, lie 0.62 -> 0.479, so3xr3 0.54 -> 0.391, rotmat9 0.31 -> 0.217, rot6d 0.27 -> 0.163; chunk closed-loop success: euclidean 0.01 -> 0.36, lie 0.01 -> 0.15, so3xr3 0.05 -> 0.23, rotmat9 0.40 -> 0.85, rot6d 0.96 -> 1.0 (l1 0.997 -> 0.994). So 1000 steps is not a plateau, and 2000 is not one either: the 2000-step runs' validation energy distance still fell over their last quarter (per head and task, the mean over seeds fell by 2% to 14%, median 7%; the val. change column), and the 4x-budget check (next note) moved nearly every metric again. The verdicts below compare heads at an equal budget of 2000 steps, not converged heads, and some of them differ from the 1000-step verdicts."
  - "THE DELTA ANOMALY, EXPLAINED: under-fitting, not a bug. (i) The metrics and the sampler are right on a right sampler: the heads' sampler driven by delta's exact denoiser (the exact-denoiser row; tests/study/test_study_exact_sampler.py) has precision 0.029 (truth 0.049), coverage 1, energy distance 0.064. (ii) The trained heads' samples are coherent chunks (5% switch mode between chunk steps; the error is the same 0.60 at every chunk step), off in every dim alike (RMS 0.30-0.40 action units to the nearest mode: not one dim, not the gripper, not late steps) and spread within an observation like the truth (0.23-0.28 vs 0.19-0.24 per dim): a blob around the two modes, not at them. (iii) Per noise level (`python -m vla_lie_head.study.diagnose`, euclidean seed 0): the clean estimate is as good as the exact one at s <= 0.05 but 2-5x worse at s = 0.1-0.4 (s = 0.4: 0.102 rad / 0.125 units RMS against 0.021 exact at 1000 steps, 0.107 / 0.117 at 2000), where the exact denoiser has already chosen the mode: the network does not resolve the mode from the observation, so the sampler never commits to one. Units: sigma_min 0.02 is in state units, rad (1.1 deg) and controller units (1 mm), equal to delta's jitter (its conditional std) against a marginal std of about 0.2 rad / 0.4 units; the last clean estimate is at s = 0.03, which the exact row shows costs nothing. (iv) Training longer helps slowly: euclidean precision 0.604 +- 0.008 (1000 steps) -> 0.586 (2000, seed 0) -> 0.48 (4000, one pilot run), and l1 is under-fit too (0.181 +- 0.008 -> 0.125 -> 0.089); EDM loss weighting (pilot, 1000 steps) did not change it (0.592 euclidean, 0.599 lie); nor did a wider and deeper denoiser (width 128, 3 layers, 4 attention heads; pilot, 1000 steps: precision 0.601), so it is not capacity. The pilots' numbers: results/study_pilots/. So delta's verdicts are those of under-fit heads. As a negative control it reads almost as it should at 2000 steps: euclidean, so3xr3, lie and rot6d tie on energy distance (0.269 / 0.270 / 0.279 / 0.279, 5 seeds each, not beyond the seed spread), only rotmat9 is worse (0.293), all far from the exact denoiser's 0.064; at 1000 steps (results/study_1000steps/) euclidean and so3xr3 had beaten lie, rot6d and rotmat9 beyond the spread, a difference in how fast the parameterizations fit (for |omega| <= 0.45 rad the SE(3) coupling changes the noise by a few percent), which is a caution for the other tasks' verdicts at an unconverged budget."
  - "LONG-BUDGET CHECK, 8000 STEPS (4x; declared before it ran, with how it would be read): keypose and chunk, all 6 heads, training seeds 0 and 1, every other setting as above, eval_every 400; 24 runs, 43.6 min on 2 shared cores (results/study_8000steps/, its own report summary.md with 2-seed tables; the comparison: results/budget_check_8000steps.md, `python -m vla_lie_head.study.budget results/study results/study_8000steps`; delta was not rerun). (i) 2000 steps is not a plateau: 50 of 54 head-metric pairs moved by more than 2 seed stds of the 2000-step spread, all toward the truth; energy distance 2000 -> 8000 (5-seed mean -> 2-seed mean): keypose rotmat9 0.16 -> 0.096, rot6d 0.184 -> 0.121, so3xr3 0.193 -> 0.168, euclidean 0.213 -> 0.171, lie 0.28 -> 0.187, l1 1.55 -> 1.45; chunk rot6d 0.163 -> 0.104, rotmat9 0.217 -> 0.118, so3xr3 0.391 -> 0.154, lie 0.479 -> 0.237, euclidean 0.554 -> 0.42, l1 0.817 -> 0.757; chunk closed-loop success: every head 1.0 at 8000 steps except lie 0.992 (at 2000: rot6d 1.0, l1 0.994, rotmat9 0.85, euclidean 0.36, so3xr3 0.23, lie 0.15), so that metric no longer separates the heads. (ii) 8000 is not a plateau everywhere either: the validation energy distance fell by 3-9% over the last quarter on keypose (its curves are nearly flat after about 4000 steps, within the validation noise) and by 0-21% on chunk (so3xr3 -21%, rot6d -16%, lie -8%: still falling). (iii) The energy-distance ranking did not change with the budget on either task: keypose rotmat9 > rot6d > so3xr3 > euclidean > lie > l1, chunk rot6d > rotmat9 > so3xr3 > lie > euclidean > l1, at 2000 steps (5 seeds, and on seeds 0-1 alone) and at 8000 (seeds 0-1); precision and mode-weight error keep the same best head (keypose rotmat9, chunk rot6d); keypose coverage changes its best (rot6d 1.0 vs rotmat9 0.997). So the 2000-step verdicts on which parameterization is best hold at 4x the budget, while the gaps shrink (chunk so3xr3 is within 0.05 of rot6d at 8000). lie vs euclidean at 8000: keypose lie worse (0.187 vs 0.171), chunk lie better on energy distance (0.237 vs 0.42) but worse on precision (0.63 vs 0.28) and mode-weight error (0.80 vs 0.56). Two seeds give weak tests: on energy distance the 8000-step report calls chunk rot6d beyond the seed spread only against lie and l1, and no keypose head beyond it."
  - "The first full run (300 steps, standard prior, sigma_max 2 / 2 pi) is kept in results/study_first_run/ with its report; see the settings paragraph above for why it was superseded."
  - "CONDITIONING (b), the tiny VLA backbone end to end: `python scripts/run_experiment.py --config configs/experiment_vla.yaml` (l1, euclidean, lie x 3 training seeds, 1000 steps each; seed 0 was trained last session, seeds 1-2 this session: 6 trainings in 8.5 min on 2 cores beside other work; the measurements were then rerun on a quieter machine, 1.5 min, so that the latencies are not those of a loaded one). Results: [docs/results_vla.md](results_vla.md) and results/vla/ (scored against held-out demonstrations, not the truth). Rotation error l1 / euclidean / lie 1.24 +- 0.05 / 2.67 +- 0.04 / 2.71 +- 0.03 deg, translation 0.101 / 0.234 / 0.240 units, near neither mode on bimodal scenes 0.06 / 0.65 / 0.61: lie vs euclidean within the seed spread on every metric; l1 better than both score heads on rotation and translation error beyond the spread, and both score heads cover both modes in more scenes (0.50 / 0.60 vs 0.00)."
