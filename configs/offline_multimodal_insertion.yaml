# Offline evaluation on multimodal demonstrations (issue 14): the usual error rows, plus each
# sampler's integration error against the model's own Euler-100 solution from the same noise
# (Euler-200 as a check; the two-stage grid with the plain local velocity as an ablation row),
# mode coverage (which demonstrated mode each of several draws lands nearest) and the energy
# distance between each sampler's draws and the demonstrations at the nearest states:
#   rtvla offline configs/offline_multimodal_insertion.yaml
name: offline_multimodal_insertion
checkpoint: runs/train_multimodal_insertion/model.pt
dataset: data/insertion_multimodal
windows: 256
actions_per_window: 1
samplers:
  - {name: euler, params: {steps: 10}, label: euler10}
  - {name: euler, params: {steps: 2}, label: euler2}
  - {name: uniform2}
  - {name: two_stage, params: {tau: 0.3, clip: 20.0}, label: two_stage}
reference: euler10
velocity_field: {enabled: true, steps: 10, windows: 32}
spread: {enabled: false}
integration:
  enabled: true
  reference_steps: 100
  check_steps: 200
  windows: 64
  draws: 4
  local_ablation: true
modes:
  enabled: true
  column: mode
  windows: 64
  draws: 8
  min_gap: 0.2     # frames whose two modes' reference chunks differ less are left out
  between: 0.25    # a draw farther than 0.25 x the gap from its nearest mode is "between"
distance:          # energy distance of each sampler's draws to the demonstrations there
  enabled: true
  windows: 32
  draws: 8
  references: 8    # the nearest-state frames of the 8 nearest other episodes
  estimator: u     # unbiased U-statistic (v: >= 0 but favours collapsed samplers)
fk:
  scene: bimanual_viperx_insertion.xml
seed: 0
device: cpu
torch_threads: 1
out_dir: runs/offline_multimodal_insertion
progress: true
