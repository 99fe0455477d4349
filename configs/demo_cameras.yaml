# The camera-only policy: the MuJoCo ALOHA robot on transfer_cube driven by a flow policy that
# sees the joint state and three 128x128 cameras (no object poses, no episode time), keypoint
# image encoder (checkpoints/default/README.md); synchronous execution, Euler with 10 steps,
# the latency chain off, virtual clock:
#   rtvla run configs/demo_cameras.yaml
name: demo_cameras
seed: 0
duration_s: null
episodes: 3
clock:
  kind: virtual
  model_latency: {kind: fixed, ms: 0}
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
    width: 128
    height: 128
    fps: 30
    latency:
      camera_offset: {kind: "off"}
      camera_readout: {kind: "off"}
      proprio: {kind: "off"}
      command: {kind: "off"}
policy:
  name: flow
  params: {checkpoint: checkpoints/default/transfer_cube_cameras.pt, torch_threads: 1}
strategy:
  name: sync
sampler:
  name: euler
  params: {steps: 10}
