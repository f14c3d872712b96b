# The out-of-the-box run: `accelerate launch --config_file configs/accelerate/local.yaml scripts/finetune.py --head lie`
# (or `python scripts/finetune.py ...`).
# Tiny random-init backbone with LoRA, the synthetic demo dataset (built at data.data_dir on first use), CPU,
# a few hundred steps in a few minutes on a 2-core machine. Every field can be overridden: `--set optim.lr=1e-3`
# or a positional `optim.lr=1e-3`. `--head` picks the head; `heads.<name>` below tunes that head for this run.
seed: 7

policy:
  backbone:
    name: tiny
    image_size: 56          # 4x4 patches of 14 px per image: enough for a CPU demo
    num_images: 2           # third-person + wrist
    proprio_dim: 8
    use_lora: true
    lora_rank: 32
    lora_alpha: 16
    attn_implementation: sdpa
    seed: 0
  chunk_size: 8
  action_dim: 7
  center_crop: true
  crop_area: 0.9

heads:                      # applied on top of the head's registered defaults when that head is chosen
  l1: {}
  # CPU recipe of both score heads (identical, so that they differ only in geometry): sigma_min 0.02 keeps
  # training off the noise levels whose noise no network can predict (below ~0.05 the eps loss is ~1 whatever
  # the weights), and lambda_pos 10 weights the clean estimate's translation; on the demo data this took the
  # lie head from 3.83 deg / 0.403 to 2.80 deg / 0.250 validation error at 800 steps.
  euclidean: {width: 128, num_layers: 2, num_inference_steps: 10, sigma_min: 0.02, lambda_pos: 10.0}
  lie: {width: 128, num_layers: 2, num_inference_steps: 10, sigma_min: 0.02, lambda_pos: 10.0}

data:
  data_dir: data/demo
  val_fraction: 0.1
  split_seed: 0
  augment: true
  center_crop: true

loader:
  make_demo_if_missing: true
  num_workers: 0
  max_val_samples: 128

optim:
  lr: 1.0e-3
  weight_decay: 0.0
  warmup_steps: 20
  num_steps_before_decay: 400
  decay_factor: 0.1
  max_grad_norm: 1.0
  batch_size: 8
  grad_accumulation_steps: 1
  max_steps: 500
  mixed_precision: "no"

run:
  output_dir: runs
  run_name: null            # default: <head>-seed<seed>
  log_every: 10
  eval_every: 250
  val_batch_size: 32
  save_every: 250
  keep_last: 2
  save_frozen_weights: false
  tensorboard: true
  progress_bar: true
  num_threads: 1            # small CPU ops: one intra-op thread is up to 20x faster on a busy 2-core machine
