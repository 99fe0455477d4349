# Scripted-expert demonstrations of insertion, three 224x224
# cameras, latency chain off (a demonstration is the plan itself), recorded at 50 Hz:
#   rtvla collect configs/collect_insertion.yaml --episodes 50 --out data/insertion
#   rtvla collect configs/collect_insertion.yaml --episodes 100 --dry-run   # success rates
name: collect_insertion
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
  params: {task: insertion, jitter: true}
strategy:
  name: naive_async
