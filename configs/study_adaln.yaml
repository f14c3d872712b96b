# The geometry study, second instrument (issue 20, item 4: "a negative control that controls"). Everything is
# configs/study.yaml's (tasks, heads, seeds, the 8000-step budget, the sampler rule, the floors, the analysis plan)
# except two settings of the score heads' denoiser, the same for every score head, written here before any run
# of this file (what decided them: results/study_fair/pilots/README.md, delta pilots of seed 0 only):
#  * conditioning: adaln -- the features and the noise level scale, shift and gate every block of the denoiser
#    (heads/layers.AdaLNBlock) instead of being added to its tokens once. With additive conditioning no score
#    head committed to delta's modes at 8000 steps (coverage 0.32-0.52, every floor 1.0); the noise a denoiser
#    predicts is a quotient, (x_t - x0(obs)) / s, which additive conditioning leaves to the MLPs to learn.
#  * denoiser_input: executed_embedding -- the group geometries see [vec R_t, the executed translation] (what
#    L_pos already compares). It differs from study.yaml's embedding only for lie on delta targets, where
#    exp_SE3's translation J_l(omega) v is a pose no controller executes (OSC_POSE executes (exp(omega), a[0:3])).
#    For the pose tasks (keypose, chunk) and every other geometry the input is unchanged.
# Issue 9's ablation ran under study.yaml and stays in docs/results.md; it is not repeated here.
# python scripts/run_experiment.py --config configs/experiment_cpu_adaln.yaml   (runs delta first: see the README)
base: study.yaml
runs_dir: runs/study_adaln
output_dir: results/study_adaln
docs_path: docs/results_adaln.md
head_settings:
  score: {conditioning: adaln, denoiser_input: executed_embedding}
ablation: null
report_notes:
  - "SETTINGS, DECIDED BEFORE ANY RUN OF THIS CONFIGURATION (issue 20, item 4): configs/study.yaml's study with the score denoisers' conditioning through adaptive LayerNorm and the executed-translation embedding, for every score head and task. What was seen before: delta pilots of seed 0 at 8000 steps (results/study_fair/pilots/README.md): with adaLN, euclidean and so3xr3 committed (coverage 1.0), lie with study.yaml's embedding did not (0.35) and with its principal-log state did (0.98). No keypose or chunk number under this configuration was seen before its runs."
