# Offline evaluation on held-out transfer-cube demonstrations (the report's sec. 6.2, App. D),
# of the shipped default checkpoint on the data it was trained on (its 10 held-out episodes):
#   rtvla collect configs/collect_default.yaml --episodes 300 --out data/transfer_cube_default
#   rtvla offline configs/offline_transfer_cube.yaml
# A camera model instead: `rtvla collect configs/collect_transfer_cube.yaml --episodes 50
# --out data/transfer_cube`, `rtvla train configs/train_images.yaml --dataset
# data/transfer_cube`, then add `--checkpoint checkpoints/train_images/best.pt --dataset
# data/transfer_cube` to the offline command.
# Paths can be overridden: --checkpoint CKPT --dataset DIR --out DIR --windows N.
# Each selected frame is one policy call on its recorded observation; chunk[0] is compared with
# the recorded action (actions_per_window: 1, as in the report). Every sampler sees the same
# frames and the same initial noise per frame.
name: offline_transfer_cube
checkpoint: checkpoints/default/transfer_cube_state.pt
dataset: data/transfer_cube_default
# Held-out episodes: leave both unset to use the episodes the checkpoint was validated on (it
# records them; older checkpoints: the last `dataset.val_episodes`); or set `held_out: N`
# (last N) or `episodes: [i, j, ...]`.
held_out: null
episodes: null
windows: 256             # evenly spaced frames over the held-out episodes (null: all frames)
actions_per_window: 1
samplers:
  - {name: euler, params: {steps: 10}, label: euler10}
  - {name: uniform2}
  - {name: two_stage, params: {tau: 0.3, clip: 20.0}, label: two_stage}
reference: euler10       # ratios (MAE/ref, speedup) are against this row
velocity_field:          # r_k and theta_k of 10-NFE Euler (sec. 4.1), plotted to PNG
  enabled: true
  steps: 10
  windows: 32
spread:                  # several noise draws per frame: error = bias + sampling spread
  enabled: true
  draws: 8
  windows: 64
fk:                      # TCP errors by MuJoCo forward kinematics of the ALOHA arms
  scene: bimanual_viperx_transfer_cube.xml
seed: 0
device: cpu
torch_threads: 2
out_dir: runs/offline_transfer_cube
progress: true
