# The demo: the MuJoCo ALOHA robot on transfer_cube driven by the shipped default checkpoint
# (a flow policy trained by `rtvla train` on `rtvla collect` demonstrations; it sees the joint
# state and the cube's pose, see checkpoints/default/README.md), synchronous execution,
# Euler with 10 steps, the latency chain off, virtual clock. One episode per cube condition:
#   rtvla run configs/demo.yaml                    # prints success k/3
#   rtvla run configs/demo.yaml --episodes 150 --set seed=1000 --no-status   # 50 per condition
#   rtvla run configs/demo.yaml --clock real       # the same in real time, status on :8765
# The kinematic test robot demo is configs/demo_kinematic.yaml.
name: demo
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
    cameras: []
    privileged: true
    latency:
      camera_offset: {kind: "off"}
      camera_readout: {kind: "off"}
      proprio: {kind: "off"}
      command: {kind: "off"}
policy:
  name: flow
  params: {checkpoint: checkpoints/default/transfer_cube_state.pt, torch_threads: 1}
strategy:
  name: sync
sampler:
  name: euler
  params: {steps: 10}
