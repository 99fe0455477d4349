# The kinematic demo: the kinematic test robot driven by the scripted policy with naive async
# execution. Runs anywhere in a blink: `rtvla run configs/demo_kinematic.yaml` (virtual clock).
name: demo_kinematic
seed: 0
duration_s: 10
clock:
  kind: virtual
  model_latency: {kind: normal, ms: 61.6, std_ms: 6.2}
rates:
  observation_hz: 30
  inference_hz: 3
  publish_hz: 50
robot:
  name: kinematic
  params:
    dof: 14
    command_delay: {kind: normal, mean_ms: 15.3, std_ms: 5.4}
    feedback_delay: {kind: normal, mean_ms: 26.4, std_ms: 6.2}
policy:
  name: scripted
  params: {horizon: 50}
strategy:
  name: naive_async
sampler:
  name: euler
  params: {steps: 10}
