# The methods of configs/eval_paper.yaml under stress: 2x and 4x the report's model latency
# (every method's latency scaled, RTC's guided cost included), where the methods should
# separate. Same base run, chunk-duration choice (30 Hz, time_scale 0.6), paired seeds.
#   rtvla eval configs/eval_stress.yaml
#   rtvla eval configs/eval_stress.yaml --set trials=2      # a quick look
# Insertion is not here: this config runs the privileged state policies, and those are
# transfer-cube only (they see one object's pose, insertion has two). The shipped insertion
# policy is camera-only (checkpoints/default/insertion_cameras.pt, in configs/eval_cameras.yaml);
# with a state insertion checkpoint add a condition
#   {name: insertion, set: {robot.params.task: insertion, robot.params.conditions: null,
#    policy.params.checkpoint: <insertion checkpoint>}}
# (a method whose own checkpoint is cube-only would then need its insertion variant too).
name: eval_stress
trials: 10
seed: 1000
baseline: sync
joint: left_j3
workers: 2
run:
  clock: {kind: virtual}
  rates: {observation_hz: 30, publish_hz: 30}
  resample: {time_scale: 0.6}
  delay: {statistic: max, window: 10, initial_ms: 150, margin_ms: 0}
  robot:
    name: mujoco_aloha
    params:
      task: transfer_cube
      time_limit_s: 20
      cameras: []
      privileged: true   # the default checkpoint sees the cube's pose; latency chain: defaults
  policy:
    name: flow
    params: {checkpoint: checkpoints/default/transfer_cube_state.pt, torch_threads: 1}
  strategy: {name: sync}
conditions:
  - {name: medium_red_2x, set: {robot.params.conditions: [medium_red]}, latency_factor: 2}
  - {name: medium_red_4x, set: {robot.params.conditions: [medium_red]}, latency_factor: 4}
  - {name: small_purple_4x, set: {robot.params.conditions: [small_purple]}, latency_factor: 4}
methods:
  - label: sync
    strategy: {name: sync}
    sampler: {name: euler, params: {steps: 10}}
    model_latency: {kind: normal, ms: 61.6, std_ms: 6.2}
  - label: naive_async
    paper: naive_async
    strategy: {name: naive_async}
    sampler: {name: euler, params: {steps: 10}}
    rates: {inference_hz: 1}
    model_latency: {kind: normal, ms: 61.6, std_ms: 6.2}
  - label: temporal_ensembling
    strategy: {name: temporal_ensembling, params: {m: 0.01}}
    sampler: {name: euler, params: {steps: 10}}
    model_latency: {kind: normal, ms: 61.6, std_ms: 6.2}
  - label: temporal_smoothing
    paper: temporal_smoothing
    strategy: {name: temporal_smoothing, params: {min_overlap: 8}}
    sampler: {name: euler, params: {steps: 10}}
    rates: {inference_hz: 3}
    model_latency: {kind: normal, ms: 61.6, std_ms: 6.2}
  - label: rtc
    paper: rtc
    strategy: {name: rtc, params: {schedule: exp, beta: 5.0, guidance: vjp}}
    sampler: {name: euler, params: {steps: 10}}
    rates: {inference_hz: 3}
    model_latency: {kind: normal, ms: 123.4, std_ms: 12.4}  # guided steps: + one VJP each
  - label: training_time_rtc
    paper: training_time_rtc
    strategy: {name: training_time_rtc}
    sampler: {name: euler, params: {steps: 10}}
    checkpoint: checkpoints/methods/training_time_rtc.pt
    rates: {inference_hz: 1}
    model_latency: {kind: normal, ms: 61.6, std_ms: 6.2}
  - label: legato
    paper: legato
    strategy: {name: legato, params: {ramp: 10}}
    sampler: {name: euler, params: {steps: 5}}
    checkpoint: checkpoints/methods/legato.pt
    rates: {inference_hz: 2, publish_hz: 50}
    model_latency: {kind: normal, ms: 36.8, std_ms: 3.7}
  - label: legato_fast
    paper: legato
    strategy: {name: legato, params: {ramp: 10}}
    sampler: {name: euler, params: {steps: 5}}
    checkpoint: checkpoints/methods/legato.pt
    rates: {inference_hz: 2, publish_hz: 50}
    model_latency: {kind: normal, ms: 36.8, std_ms: 3.7}
    set: {resample.time_scale: 1.0}
  - label: vlash
    paper: vlash
    strategy: {name: vlash}
    sampler: {name: euler, params: {steps: 10}}
    checkpoint: checkpoints/methods/vlash.pt
    rates: {inference_hz: 2}
    model_latency: {kind: normal, ms: 61.6, std_ms: 6.2}
