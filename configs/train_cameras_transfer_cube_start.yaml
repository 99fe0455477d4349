# Fine-tune of the camera-only transfer-cube policy with the auxiliary head regressing the
# cube's initial pose on every frame (auxiliary.target: episode_start), the fix the
# localization check pointed to (checkpoints/default/README.md): 1,500 steps from the first-recipe
# camera checkpoint, lr 1e-4 -> 1e-5. A record of that experiment (8.0%): the first-recipe
# checkpoint is no longer shipped; to rerun, take it from git history first:
#   mkdir -p runs/first_recipe && git show 0619672:checkpoints/default/transfer_cube_cameras.pt \
#       > runs/first_recipe/transfer_cube_cameras.pt
#   rtvla train configs/train_cameras_transfer_cube_start.yaml
name: train_cameras_transfer_cube_start
seed: 0
out_dir: runs/train_cameras_transfer_cube_start
steps: 1500
batch_size: 16
torch_threads: 1  # 2 threads thrash when anything else runs on a 2-core machine
dataset:
  kind: lerobot
  root: data/cameras_transfer_cube
  val_episodes: 8
  state_features: [observation.state]
model:
  action_dim: 14
  state_dim: 14
  horizon: 50
  cameras: [top, left_wrist, right_wrist]
  image_size: 64
  camera_sizes: {top: 96}
  image_encoder: keypoints
  keypoints: 16
  trunk_channels: 32
  aux_dim: 7
  width: 128
  heads: 4
  prefix_layers: 2
  expert_layers: 4
augment:
  random_shift: 0.05
auxiliary:
  features: [observation.environment_state]
  weight: 1.0
  target: episode_start
objective:
  name: two_stage
  params: {}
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
  windows: 128
  samplers:
    - {name: euler, params: {steps: 10}}
    - {name: two_stage}
checkpoint_every: 500
init_from: runs/first_recipe/transfer_cube_cameras.pt
