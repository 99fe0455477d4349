# Multimodal demonstrations (issue 14): the scripted expert on transfer_cube with the 'multimodal'
# variant set: each episode follows one of two modes, drawn from its seed:
# the cube carried to a low (z 0.20 m) or a high (z 0.32 m) handover point.
# The mode goes to meta/rtvla_episode_metadata.parquet (columns mode, mode_name); the policy
# never sees it. State only, latency chain off, privileged observations on, 50 Hz, virtual time:
#   rtvla collect configs/collect_multimodal_transfer_cube.yaml --episodes 200 --out data/transfer_cube_multimodal
# Each mode on its own (policy.params.mode: 0 or 1) with --dry-run.
name: collect_multimodal_transfer_cube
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
  params: {task: transfer_cube, jitter: true, variants: multimodal}
strategy:
  name: naive_async
