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
  # The budget, declared before the final runs (issue 20, item 7): 8000 steps for every head, task and seed (4x
  # issue 9's 2000, which was no plateau; issue 9's 8000-step check had keypose curves nearly flat after ~4000
  # steps and chunk still falling by up to 21%), the same LR schedule; whether each run plateaued (validation
  # change over the last quarter <= 3%) is stated per run in the report, not tuned.
  steps: 8000
  batch_size: 128
  lr: 0.002
  decay_start: 0.5
  final_lr_fraction: 0.05
  eval_every: 400
  val_scenes: 32
  val_truth: 32
  val_samples: 16
  pool_scenes: 16384
  num_inference_steps: 10
  # pass_observation: the standardized observation reaches every head beside the MLP's features (issue 20: the
  # MLP alone let a linear probe recover delta's modes only to 0.10 rad / 0.12 units, the heads' bottleneck)
  encoder: {hidden_dim: 128, num_layers: 2, feature_dim: 64, pass_observation: true}
  # the seeds of one task x head train together as one ensemble (study/ensemble.py: each run's numbers as alone,
  # to float32 tolerance; 1.33-1.5x runs per CPU-hour, results/bench/study_throughput*.json); not in the run key
  ensemble_seeds: true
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
  - "SETTINGS, DECIDED BEFORE THE FINAL RUNS (issue 20): everything above -- the input rule, no skip, executed L_pos, the sampler rule, the floors, the observation beside the encoder's features, the analysis plan, the ablation and the 8000-step budget -- was written into this file before any final run started. Before that, only delta pilots (seed 0, results/study_fair/pilots/README.md) were looked at; they decided the flat geometries' input (exp of a flat axis-angle is not one-to-one) and showed that neither a skip nor dropping the features' LayerNorm changed delta's fit at 4000 steps. No pose-task or head-vs-head number was seen before the runs."
  - "WRITTEN AFTER THE RUNS (a reading, not a setting; nothing was changed or rerun after seeing them): on delta, the negative control, lie's energy distance exceeds euclidean's by 0.023 (Holm p 0.014), but lie's floor exceeds euclidean's by 0.020 under the pre-registered sampler rule, and the gaps to floor tie (euclidean 0.110, lie 0.113, so3xr3 0.115, rotmat9 0.121, rot6d 0.126): the difference is the sampler settings', not the training's. No score head commits on delta (coverage 0.32-0.52 against 1.0 for every floor): the conditioning carries the modes (probe error ~1e-8 rad), the denoiser's fit at 8000 steps does not. 25 of 114 runs met the 3% plateau rule, so the ranking is at this declared budget, not at convergence. The chunk ablation ran last (its 12 runs finished after this note's first version): lie 0.307 with issue 9's instrument (principal-log input, state L_pos), 0.272 with the executed L_pos alone, 0.221 with the continuous input alone, 0.211 with both; so3xr3 0.201 -> 0.192. On chunk the input was most of the instrument's cost, and with both fixes lie still trails so3xr3 and euclidean."
