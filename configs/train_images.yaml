# Train the image + state flow policy (three cameras, as the ALOHA scenes have) with the
# two-stage objective. Use with a camera dataset: `rtvla train configs/train_images.yaml
# --dataset DIR`; as written it trains on generated trajectories with rendered dot images.
name: train_images
seed: 0
out_dir: checkpoints/train_images
steps: 6000
batch_size: 16
torch_threads: 1  # 2 threads thrash when anything else runs on a 2-core machine
dataset:
  kind: generated
  generated: {episodes: 24, length: 200, image_size: 64}
  val_episodes: 3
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
optimizer:
  lr: 3.0e-4
  end_lr: 3.0e-5
  warmup_steps: 200
validation:
  every: 500
  windows: 128
  samplers:
    - {name: euler, params: {steps: 10}}
    - {name: two_stage}
checkpoint_every: 500
