# Issue 23, condition (b): the tiny random-init VLA backbone (LoRA) on the rendered frames of the same scripted
# demos as condition (a) (configs/libero_state.yaml), at the largest budget that fits about one CPU-hour per
# training on this machine (measured: ~4.5 steps/s at batch 16 with one thread on a busy 2-core machine).
# A tiny backbone from scratch on 50 demos may well reach 0% success; that is a reported outcome.
seed: 7

policy:
  backbone:
    name: tiny
    image_size: 56          # 4 x 4 patches of 14 px per image (the demos are 128 px)
    num_images: 2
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

heads:
  l1: {}
  euclidean: &score {width: 128, num_layers: 2, num_inference_steps: 10, sigma_min: 0.02, lambda_pos: 10.0,
                     denoiser_input: embedding, precondition: false, pos_loss_coordinates: executed}
  lie: *score

data:
  data_dir: data/libero_scripted/regenerated
  val_fraction: 0.1
  split_seed: 0
  augment: true             # OFT's random 90%-area crop + colour jitter
  center_crop: true
  episode_end: oft

loader:
  make_demo_if_missing: false
  num_workers: 0
  max_val_samples: 256

optim:
  lr: 1.0e-3
  weight_decay: 0.0
  warmup_steps: 100
  num_steps_before_decay: 7500
  decay_factor: 0.1
  max_grad_norm: 1.0
  batch_size: 16
  grad_accumulation_steps: 1
  max_steps: 10000
  mixed_precision: "no"

run:
  output_dir: runs/libero_vision
  run_name: null
  log_every: 50
  eval_every: 1000
  val_batch_size: 32
  save_every: 1000
  keep_last: 1
  save_frozen_weights: false
  tensorboard: false
  progress_bar: true
  num_threads: 1
