# Train the state-only flow policy with the report's two-stage SnapFlow objective.
# `rtvla train configs/train_state.yaml --dataset DIR` trains on a LeRobot dataset (e.g. from
# `rtvla collect`); as written it trains on generated trajectories, so it runs anywhere.
# The optimizer follows the report's Appendix B except the learning rate and warm-up: the
# report fine-tunes pi0.5 (peak 2.5e-5); this small model trains from scratch.
name: train_state
seed: 0
out_dir: checkpoints/train_state
steps: 6000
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
  lr: 3.0e-4
  end_lr: 3.0e-5
  warmup_steps: 200
  betas: [0.9, 0.95]
  eps: 1.0e-8
  weight_decay: 0.01
  grad_clip: 1.0
validation:
  every: 500
  windows: 256
  samplers:
    - {name: euler, params: {steps: 10}}
    - {name: uniform2}
    - {name: two_stage}
checkpoint_every: 500
