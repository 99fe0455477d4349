# The trained flow policy (state-only) on the kinematic test robot, sampled with the report's
# two-stage 2-NFE schedule. Train first: `rtvla train configs/train_state.yaml`, then
# `rtvla run configs/run_flow_kinematic.yaml` (or --set policy.params.checkpoint=PATH).
# Swap the sampler with --set sampler.name=euler --set sampler.params.steps=10.
name: flow_kinematic
seed: 0
duration_s: 10
clock:
  kind: virtual
  model_latency: {kind: normal, ms: 21.956, std_ms: 2.0}  # the report's two-stage timing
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
  name: flow
  params:
    checkpoint: checkpoints/train_state/last.pt
    torch_threads: 1
strategy:
  name: naive_async
sampler:
  name: two_stage
  params: {tau: 0.3, clip: 20.0}
