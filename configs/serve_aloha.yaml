# Serve the shipped camera checkpoint to openpi's ALOHA observation layout:
#   state (14,), images cam_high / cam_left_wrist / cam_right_wrist uint8 (3, 224, 224) or
#   (224, 224, 3), prompt; the report client's names top_head / hand_left / hand_right too.
# The server maps the names to the policy's cameras and resizes 224 -> 64 itself.
#   rtvla serve configs/serve_aloha.yaml [--host 127.0.0.1] [--port 8000] [--shm aloha]
name: serve_aloha
host: 127.0.0.1
port: 8000
api_key: null
max_frame_bytes: 8388608
policy:
  name: flow
  params: {checkpoint: checkpoints/default/transfer_cube_cameras.pt, torch_threads: 1}
sampler:
  name: euler
  params: {steps: 10}
robot: {action_dim: 14, state_dim: 14, control_period: 0.02}
cameras:
  cam_high: top
  cam_left_wrist: left_wrist
  cam_right_wrist: right_wrist
  top_head: top
  hand_left: left_wrist
  hand_right: right_wrist
batching: {enabled: true, window_ms: 2.0, max_batch: 8}
