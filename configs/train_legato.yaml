# Legato (arXiv 2602.12978): fine-tune the shipped default checkpoint towards the velocity
# the omega-anchored sampler needs on the Euler-5 grid (the report's Legato runs 5 NFE),
# d ~ U{0..10}, r ~ U{0..50} as the report's repository. Deploy it with Euler-5 and the
# legato_anchor hooks. Figures: checkpoints/methods/README.md.
name: train_legato
seed: 0
out_dir: runs/train_legato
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
  name: legato
  params:
    max_delay: 10
    max_ramp: 50
    sampler: {name: euler, params: {steps: 5}}
    weighting: output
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
    - {name: euler, params: {steps: 5}}
    - {name: euler, params: {steps: 10}}
checkpoint_every: 500
