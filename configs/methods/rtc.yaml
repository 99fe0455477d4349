# Inference-time RTC.
# MuJoCo ALOHA transfer cube in virtual time with the report's timing: the driver's
# latency chain on (its defaults are the report's Table 1), model latency
# 123.4 +- 12.4 ms: the cost model T = T_cond + N k T_step
# with 12.06 and 4.95 ms and k = 2.25, the cost of a guided (vjp) step in plain steps:
# benchmarks/sampler_cost.py measured 2.1-2.4 (README, two runs) and 1.92 (a third),
# this CPU, 1 thread; k is the middle of the two runs; std scaled alike;
# inference 3 Hz (the report's Table 3);
# publish 50 Hz (the sim's control rate).
#   rtvla run configs/methods/rtc.yaml          # 3 episodes, one per cube condition
#   rtvla run configs/methods/rtc.yaml --episodes 30 --set seed=1000 --no-status
# Chunk duration: the policy predicts 50 actions at 50 Hz (1 s); the report's chunks span 1.67 s
# (50 actions at 30 Hz), so at 1 Hz inference 1 s chunks would never overlap. As in
# configs/eval_paper.yaml, `resample.time_scale: 0.6` stretches a chunk over 1.67 s (each
# action 1.67 publish ticks, linearly resampled onto the 50 Hz grid): the task runs at 0.6x
# speed, hence the 20 s time limit. d is the `delay` block's estimate, per request.
name: method_rtc
seed: 0
duration_s: null
episodes: 3
clock:
  kind: virtual
  model_latency: {kind: normal, ms: 123.4, std_ms: 12.4}
rates:
  observation_hz: 50
  inference_hz: 3
  publish_hz: 50
resample: {time_scale: 0.6}
delay: {statistic: max, window: 10, initial_ms: 150, margin_ms: 0}
robot:
  name: mujoco_aloha
  params:
    task: transfer_cube
    conditions: [small_purple, large_pink, medium_red]
    time_limit_s: 20
    cameras: []
    privileged: true   # the checkpoints see the cube's pose; latency chain: the defaults
policy:
  name: flow
  params: {checkpoint: checkpoints/default/transfer_cube_state.pt, torch_threads: 1}
strategy:
  name: rtc
  params: {schedule: exp, beta: 5.0, guidance: vjp}
sampler:
  name: euler
  params: {steps: 10}
