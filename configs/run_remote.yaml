# The MuJoCo ALOHA transfer-cube demo with the policy served elsewhere: `policy: remote`
# against `rtvla serve configs/serve_state.yaml` (the default state checkpoint, which also
# reads the cube's pose: privileged robot). Real clock: a remote call takes wall time, which
# a virtual clock would not wait for.
#   rtvla serve configs/serve_state.yaml --port 8000 &
#   rtvla run configs/run_remote.yaml [--set policy.params.url=shm://NAME]
name: run_remote
seed: 0
duration_s: null
episodes: 1
clock:
  kind: real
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
  name: remote
  params: {url: "ws://127.0.0.1:8000", framing: openpi}
strategy:
  name: sync
sampler:
  name: euler
  params: {steps: 10}
inference:  # ride out a server restart: fail fast, retry every 0.1 s for up to 15 s
  max_consecutive_failures: 150
  error_backoff_s: 0.1
status:
  enabled: false
