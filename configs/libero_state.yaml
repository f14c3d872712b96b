# Issue 23, condition (a): the privileged-state policy. In place of the VLA backbone, an MLP reads the robot
# proprio and every movable object's pose (read from the demos' stored simulator states; in the simulator from
# MuJoCo), and feeds the same adapter and heads as the VLA. One policy per task; trains in CPU minutes:
#   python scripts/finetune.py --config configs/libero_state.yaml --head lie \
#       data.data_dir=data/libero_scripted/regenerated/LIVING_ROOM_SCENE2_put_both_the_alphabet_soup_and_the_tomato_sauce_in_the_basket_demo.hdf5
# The harness evaluates the result like any policy directory (it attaches the privileged state and renders no
# camera because the policy asks for it: VLAPolicy.needs_privileged_state / needs_images).
seed: 7

policy:
  backbone:
    name: state-mlp         # backbone/state_encoder.py; state_objects and proprio_dim follow the data
    use_lora: false         # trained in full
    state_hidden_dim: 128
    state_num_layers: 3
    seed: 0
  chunk_size: 8             # OFT's LIBERO chunk, executed open loop by the harness
  action_dim: 7

heads:
  l1: {}
  # One recipe for every score head, the fair study's (configs/study.yaml, issue 20): every denoiser sees a
  # continuous one-to-one embedding of its noisy state, no preconditioning skip, L_pos on the executed position;
  # the heads differ only in geometry.
  euclidean: &score {width: 128, num_layers: 2, num_inference_steps: 10, sigma_min: 0.02, lambda_pos: 10.0,
                     denoiser_input: embedding, precondition: false, pos_loss_coordinates: executed}
  lie: *score
  so3xr3: *score
  rotmat9: *score

data:
  data_dir: data/libero_scripted/regenerated   # one task's <task>_demo.hdf5 (the experiment passes each file)
  val_fraction: 0.1
  split_seed: 0
  episode_end: oft          # OFT: no sample starts in a demo's last chunk_size - 1 steps

loader:
  make_demo_if_missing: false
  num_workers: 0
  max_val_samples: 512

optim:
  lr: 1.0e-3
  weight_decay: 0.0
  warmup_steps: 100
  num_steps_before_decay: 3000
  decay_factor: 0.1
  max_grad_norm: 1.0
  batch_size: 64
  grad_accumulation_steps: 1
  max_steps: 4000
  mixed_precision: "no"

run:
  output_dir: runs/libero_state
  run_name: null            # default: <head>-seed<seed>
  log_every: 50
  eval_every: 1000
  val_batch_size: 128
  save_every: 1000
  keep_last: 1
  save_frozen_weights: false
  tensorboard: false
  progress_bar: true
  num_threads: 1
