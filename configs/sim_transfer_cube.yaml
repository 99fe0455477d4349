# The MuJoCo ALOHA robot on transfer_cube, driven by the scripted expert as a policy, with the
# report's latency chain (Table 1) and three 224x224 cameras at 30 fps. Virtual clock:
#   rtvla run configs/sim_transfer_cube.yaml --episodes 3 --no-status
# State only (much faster): add --set 'robot.params.cameras=[]'
name: sim_transfer_cube
seed: 0
duration_s: null
episodes: 3
clock:
  kind: virtual
  model_latency: {kind: normal, ms: 61.6, std_ms: 6.2}
rates:
  observation_hz: 30
  inference_hz: 3
  publish_hz: 50
robot:
  name: mujoco_aloha
  params:
    task: transfer_cube
    conditions: [small_purple, large_pink, medium_red]
    time_limit_s: 10
    cameras: [top, left_wrist, right_wrist]
    width: 224
    height: 224
    fps: 30
    privileged: true
    latency:
      camera_offset: {kind: normal, mean_ms: 17.7, std_ms: 1.8}
      camera_readout: {kind: normal, mean_ms: 32.8, std_ms: 3.3}
      proprio: {kind: normal, mean_ms: 26.4, std_ms: 6.2}
      command: {kind: normal, mean_ms: 15.3, std_ms: 5.4}
policy:
  name: expert
  params: {task: transfer_cube, horizon: 50}
strategy:
  name: naive_async
