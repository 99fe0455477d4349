# Demonstrations the shipped default checkpoint (checkpoints/default/) was trained on:
# scripted-expert transfer_cube, all three object conditions, no cameras (state only), the
# latency chain off, privileged observations on so each tick's cube pose is recorded as
# observation.environment_state. Recorded at 50 Hz in virtual time:
#   rtvla collect configs/collect_default.yaml --episodes 300 --out data/transfer_cube_default
name: collect_default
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
    cameras: []
    privileged: true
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
