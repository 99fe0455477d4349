# A flow policy on the multimodal insertion demonstrations (issue 14): state + the two object
# poses, no cameras. Collect the data first:
#   rtvla collect configs/collect_multimodal_insertion.yaml --episodes 200 --out data/insertion_multimodal
#   rtvla train configs/train_multimodal_insertion.yaml
# objective.name two_stage trains the report's sampler's objective; flow_matching the plain one
# (benchmarks/two_stage_multimodal.py trains both on the same data, seed and steps).
name: train_multimodal_insertion
seed: 0
out_dir: runs/train_multimodal_insertion
steps: 3000
batch_size: 16
torch_threads: 1
dataset:
  kind: lerobot
  root: data/insertion_multimodal
  val_episodes: 10
  state_features: [observation.state, observation.environment_state]
model:
  action_dim: 14
  state_dim: 28  # 14 joints + peg and socket position (3) and quaternion (4) each
  horizon: 50
  cameras: []
  width: 128
  heads: 4
  prefix_layers: 2
  expert_layers: 4
objective:
  name: two_stage
  params: {tau: 0.3, clip: 20.0, shortcut_weight: 0.1, flow_branch_probability: 0.5}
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
