# The camera-only insertion policy without the aux token (not shipped since: 6/50 Euler-10; the
# shipped one is train_cameras_insertion_token*.yaml; checkpoints/default/README.md): cameras and joint
# state in, no object pose, no episode time. Keypoint image encoder (a small conv trunk and a
# spatial softmax per camera: top at 128 px, wrists at 64 px), random-shift augmentation, and
# a training-only auxiliary head that regresses the object poses (recorded by the collect
# config's privileged: true) from the keypoints, on the demonstrations' frames and on 5000
# rendered start scenes (auxiliary.scenes: the demonstrations alone did not teach it to
# find the object, see checkpoints/default/README.md). Trained with the two-stage objective from
# scratch, so it serves both Euler-N and the two-stage sampler.
#   rtvla collect configs/collect_cameras_insertion.yaml --episodes 120 --out data/cameras_insertion
#   rtvla train configs/train_cameras_insertion.yaml
name: train_cameras_insertion
seed: 0
out_dir: runs/train_cameras_insertion
steps: 4000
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
  lr: 3.0e-4
  end_lr: 3.0e-5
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
