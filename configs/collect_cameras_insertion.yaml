# Demonstrations for the camera-only insertion policy (checkpoints/default/README.md): the
# scripted expert, three 128x128 cameras at 30 fps, the latency chain off, 50 Hz, virtual
# time. privileged: true records the object poses as observation.environment_state, the
# auxiliary pose head's training target; the policy never receives them as an input.
#   rtvla collect configs/collect_cameras_insertion.yaml --episodes 120 --out data/cameras_insertion
name: collect_cameras_insertion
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
    task: insertion
    conditions: [default]
    time_limit_s: 10
    cameras: [top, left_wrist, right_wrist]
    width: 128
    height: 128
    fps: 30
    privileged: true
    render_processes: 1
    latency:
      camera_offset: {kind: "off"}
      camera_readout: {kind: "off"}
      proprio: {kind: "off"}
      command: {kind: "off"}
policy:
  name: expert
  params: {task: insertion, jitter: true}
strategy:
  name: naive_async
