# The camera checkpoint, phase 2: fine-tune phase 1 (configs/train_default_cameras.yaml,
# plain flow matching) with the report's two-stage objective, fresh optimizer and schedule.
# The commands and measured figures are in checkpoints/default/README.md.
name: train_default_cameras_finetune
seed: 0
out_dir: runs/train_default_cameras_finetune
init_from: runs/train_default_cameras/model.pt
steps: 1000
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
  name: two_stage
  params: {tau: 0.3, clip: 20.0, shortcut_weight: 0.1, flow_branch_probability: 0.5}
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
