# Demonstrations for the camera checkpoint beside the default (checkpoints/default/): the
# scripted expert on transfer_cube, all three cube conditions, three 64x64 cameras at 30 fps
# (the model's image size, so nothing is resized), no privileged observations, the latency
# chain off, 50 Hz, virtual time:
#   rtvla collect configs/collect_default_cameras.yaml --episodes 150 --out data/transfer_cube_cameras
name: collect_default_cameras
seed: 0
duration_s: null
episodes: 1
clock:
  kind: virtual
rates:
  observation_hz: 50
  publish_hz: 50
robot:
  name: mujoco_aloha
  params:
    task: transfer_cube
    conditions: [small_purple, large_pink, medium_red]
    time_limit_s: 10
    cameras: [top, left_wrist, right_wrist]
    width: 64
    height: 64
    fps: 30
    privileged: false
    latency:
      camera_offset: {kind: "off"}
      camera_readout: {kind: "off"}
      proprio: {kind: "off"}
      command: {kind: "off"}
policy:
  name: expert
  params: {task: transfer_cube, jitter: true}
strategy:
  name: naive_async
