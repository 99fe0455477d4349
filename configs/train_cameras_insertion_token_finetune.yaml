# 3000 more steps for the camera-only insertion policy (train_cameras_insertion_token.yaml, 6000
# steps), from its weights with a fresh optimizer at a third of the learning rate, as the
# transfer-cube model's fine-tune; the scenes stay in the loss.
#   rtvla train configs/train_cameras_insertion_token_finetune.yaml
name: train_cameras_insertion_token_finetune
seed: 0
out_dir: runs/train_cameras_insertion_token_finetune
steps: 3000
init_from: runs/train_cameras_insertion_token/model.pt
batch_size: 16
torch_threads: 1  # 2 threads thrash when anything else runs on a 2-core machine
dataset:
  kind: lerobot
  root: data/cameras_insertion
  val_episodes: 8
  state_features: [observation.state]
model:
  action_dim: 14
  state_dim: 14
  horizon: 50
  cameras: [top, left_wrist, right_wrist]
  image_size: 64
  camera_sizes: {top: 128}
  image_encoder: keypoints
  keypoints: 16
  trunk_channels: 32
  aux_dim: 14
  aux_token: true
  width: 128
  heads: 4
  prefix_layers: 2
  expert_layers: 4
augment:
  random_shift: 0.05
auxiliary:
  features: [observation.environment_state]
  weight: 1.0
  scenes:  # rendered start scenes: the examples only the pixels can answer
    task: insertion
    count: 5000
    val_count: 64
    batch_size: 32
objective:
  name: two_stage
  params: {}
optimizer:
  lr: 1.0e-4
  end_lr: 1.0e-5
  warmup_steps: 200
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
