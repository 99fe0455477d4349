# The camera checkpoint beside the default, phase 1: plain flow matching on expert
# transfer_cube demos with three 64x64 cameras (configs/collect_default_cameras.yaml); the
# model sees the joint state and the images, no object poses. Phase 2 fine-tunes it with the
# two-stage objective (configs/train_default_cameras_finetune.yaml). Commands and measured
# figures: checkpoints/default/README.md.
name: train_default_cameras
seed: 0
out_dir: runs/train_default_cameras
steps: 3000
batch_size: 16
torch_threads: 1  # 2 threads thrash when anything else runs on a 2-core machine
dataset:
  kind: lerobot
  root: data/transfer_cube_cameras
  val_episodes: 10
  state_features: [observation.state]
model:
  action_dim: 14
  state_dim: 14
  horizon: 50
  cameras: [top, left_wrist, right_wrist]
  image_size: 64
  patch_size: 16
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
