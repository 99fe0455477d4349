# Serve the shipped default (state) checkpoint: state (14,) joints plus `object_poses` (the
# cube's pose, 7 values, Observation.extras["object_poses"] of a privileged mujoco_aloha
# robot), prompt. The metadata frame names the extra input (rtvla.required_inputs).
#   rtvla serve configs/serve_state.yaml [--port 8000]
name: serve_state
host: 127.0.0.1
port: 8000
policy:
  name: flow
  params: {checkpoint: checkpoints/default/transfer_cube_state.pt, torch_threads: 1}
sampler:
  name: euler
  params: {steps: 10}
robot: {action_dim: 14, state_dim: 14, control_period: 0.02}
extras: {object_poses: object_poses}
batching: {enabled: true, window_ms: 2.0, max_batch: 8}
