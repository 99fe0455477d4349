# The shipped default checkpoint, phase 1: plain flow matching on expert transfer_cube demos
# (configs/collect_default.yaml), state + object pose (the cube's pose from privileged
# observations), no cameras. Phase 2 fine-tunes it with the two-stage objective
# (configs/train_default_finetune.yaml). The commands and measured figures are in
# checkpoints/default/README.md.
name: train_default
seed: 0
out_dir: runs/train_default
steps: 3000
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
  name: flow_matching
  params: {}
optimizer:
  lr: 3.0e-4
  end_lr: 3.0e-5
  warmup_steps: 200
  betas: [0.9, 0.95]
  eps: 1.0e-8
  weight_decay: 0.01
  grad_clip: 1.0
validation:
  every: 1000
  windows: 256
  samplers:
    - {name: euler, params: {steps: 10}}
    - {name: two_stage}
checkpoint_every: 1000
