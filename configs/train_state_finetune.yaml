# Two-phase recipe, as the report does it (it fine-tunes a flow-matching pi0.5 with the
# two-stage objective): first `rtvla train configs/train_state.yaml --set
# objective.name=flow_matching --set objective.params={} --out checkpoints/train_state_fm`,
# then `rtvla train configs/train_state_finetune.yaml`. Measured here on generated data
# (1500 + 600 steps): the two-stage sampler's action MSE fell from 0.041 to 0.022 while
# Euler-10's stayed at 0.026-0.032; training two-stage from scratch was slower to converge.
name: train_state_finetune
seed: 0
out_dir: checkpoints/train_state_finetune
init_from: checkpoints/train_state_fm/model.pt
steps: 2000
batch_size: 16
torch_threads: 1  # 2 threads thrash when anything else runs on a 2-core machine
dataset:
  kind: generated
  generated: {episodes: 40, length: 200}
  val_episodes: 4
model:
  action_dim: 14
  state_dim: 14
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
  lr: 1.0e-4
  end_lr: 1.0e-5
  warmup_steps: 50
validation:
  every: 500
  windows: 256
  samplers:
    - {name: euler, params: {steps: 10}}
    - {name: uniform2}
    - {name: two_stage}
checkpoint_every: 500
