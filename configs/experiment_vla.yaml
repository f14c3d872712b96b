# The earlier CPU study with the tiny VLA backbone on the synthetic demo dataset (images + proprio + language),
# scored against single held-out demonstrations (not against a true distribution; see configs/study.yaml for that):
#   python scripts/run_experiment.py --config configs/experiment_vla.yaml     (about 10 minutes on 2 cores)
name: cpu_synthetic
mode: synthetic
heads: [l1, euclidean, lie]
seeds: [0, 1, 2]
runs_dir: runs/experiment
output_dir: results/vla
docs_path: docs/results_vla.md   # the report is written here too (docs/results.md links it)
parallel_jobs: 2            # one training process per core
synthetic:
  train_config: configs/default.yaml
  train_overrides: ["optim.max_steps=1000", "optim.num_steps_before_decay=750", "run.eval_every=500",
                    "run.save_every=500"]
  quick_overrides: ["optim.max_steps=40", "run.eval_every=40", "run.save_every=40", "loader.max_val_samples=32"]
  quick_seeds: [0, 1]
  test_dir: data/demo_test
  test_seed: 1000
  test_num_demos: 16
  max_test_samples: 256
  num_mode_samples: 16
  num_inference_steps: 10
  k_sweep: [1, 2, 5, 10, 20]
  latency_repeats: 20
  frame_sigmas: [0.05, 0.1, 0.2, 0.4, 0.8]
