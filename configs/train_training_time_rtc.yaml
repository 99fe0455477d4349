# Training-time RTC (Black et al., arXiv 2512.05964): fine-tune the shipped default checkpoint
# with a random clean prefix (d uniform over 0..9, token time 0, loss on i >= d) on the
# two-stage objective, so it serves Euler-N and the two-stage sampler with prefix_inpaint.
# uniform, not the reference's exp(-d): at 50 Hz the sim's delays are 2-6 ticks, which
# exp(-d) over 0..9 draws d >= 2 under 9% of the time. Figures: checkpoints/methods/README.md.
name: train_training_time_rtc
seed: 0
out_dir: runs/train_training_time_rtc
init_from: checkpoints/default/transfer_cube_state.pt
steps: 1000
batch_size: 16
torch_threads: 1  # 2 threads thrash when anything else runs on a 2-core machine
dataset:
  kind: lerobot
  root: data/transfer_cube_default
  val_episodes: 10
  state_features: [observation.state, observation.environment_state]
model:
  action_dim: 14
  state_dim: 21  # 14 joints + cube position (3) and quaternion (4)
  horizon: 50
  cameras: []
  width: 128
  heads: 4
  prefix_layers: 2
  expert_layers: 4
objective:
  name: training_time_rtc
  params:
    max_delay: 10
    delay_distribution: uniform
    base: two_stage
    base_params: {tau: 0.3, clip: 20.0, shortcut_weight: 0.1, flow_branch_probability: 0.5}
optimizer:
  lr: 1.0e-4
  end_lr: 1.0e-5
  warmup_steps: 50
  betas: [0.9, 0.95]
  eps: 1.0e-8
  weight_decay: 0.01
  grad_clip: 1.0
validation:
  every: 500
  windows: 256
  samplers:
    - {name: euler, params: {steps: 10}}
    - {name: two_stage}
checkpoint_every: 500
