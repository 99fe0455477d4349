# Scripted-expert demonstrations of transfer_cube, all three object conditions, three 224x224
# cameras, latency chain off (a demonstration is the plan itself), recorded at 50 Hz:
#   rtvla collect configs/collect_transfer_cube.yaml --episodes 50 --out data/transfer_cube
#   rtvla collect configs/collect_transfer_cube.yaml --episodes 100 --dry-run   # success rates
name: collect_transfer_cube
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
    width: 224
    height: 224
    fps: 30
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
