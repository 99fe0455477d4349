# VLASH (mit-han-lab/vlash): fine-tune the shipped default checkpoint with offset
# augmentation, o ~ U{0..8}: robot state a[t+o-1] for o > 0 (cube pose at t), target
# a[t+o : t+o+H] masked past the episode end, on the two-stage objective (Euler-N and
# two-stage both work). Figures: checkpoints/methods/README.md.
name: train_vlash
seed: 0
out_dir: runs/train_vlash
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
  name: vlash
  params:
    max_offset: 8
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
