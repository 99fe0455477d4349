# Training-time RTC.
# MuJoCo ALOHA transfer cube in virtual time with the report's timing: the driver's
# latency chain on (its defaults are the report's Table 1), model latency
# 61.6 +- 6.2 ms at 10 NFE;
# inference 1 Hz (the report's Table 3);
# publish 50 Hz (the sim's control rate).
# Needs checkpoints/methods/training_time_rtc.pt
# (the `training_time_rtc` objective, configs/train_training_time_rtc.yaml);
# the default checkpoint was not trained for this method and cannot stand in.
#   rtvla run configs/methods/training_time_rtc.yaml          # 3 episodes, one per cube condition
#   rtvla run configs/methods/training_time_rtc.yaml --episodes 30 --set seed=1000 --no-status
# Chunk duration: the policy predicts 50 actions at 50 Hz (1 s); the report's chunks span 1.67 s
# (50 actions at 30 Hz), so at 1 Hz inference 1 s chunks would never overlap. As in
# configs/eval_paper.yaml, `resample.time_scale: 0.6` stretches a chunk over 1.67 s (each
# action 1.67 publish ticks, linearly resampled onto the 50 Hz grid): the task runs at 0.6x
# speed, hence the 20 s time limit. d is the `delay` block's estimate, per request.
name: method_training_time_rtc
seed: 0
duration_s: null
episodes: 3
clock:
  kind: virtual
  model_latency: {kind: normal, ms: 61.6, std_ms: 6.2}
rates:
  observation_hz: 50
  inference_hz: 1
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
  params: {checkpoint: checkpoints/methods/training_time_rtc.pt, torch_threads: 1}
strategy:
  name: training_time_rtc
  params: {max_delay: 9}   # the checkpoint was trained with d in 0..9
sampler:
  name: euler
  params: {steps: 10}
