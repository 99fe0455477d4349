# The report's comparison (sec. 6.1.3, Tables 3, 4, 5/7) adapted to the MuJoCo ALOHA sim:
# all eight methods, the three transfer-cube conditions, 10 paired trials each (seeds
# 1000.., held-out scenes), the report's latencies (driver latency chain = its Table 1; model
# 61.6 +- 6.2 ms at 10 NFE, 36.8 ms at Legato's 5 NFE; RTC's guided steps 123.4 ms, the cost
# configs/methods/rtc.yaml states), virtual time. Method parameters, rates and checkpoints are
# those of configs/methods/*.yaml; temporal ensembling infers back to back, sync too.
#   rtvla eval configs/eval_paper.yaml                      # the full table, prints wall time
#   rtvla eval configs/eval_paper.yaml --set trials=1       # a quick run
#
# Chunk duration. The report's chunks are 50 actions published at 30 Hz: 1.67 s. The sim's
# policy predicts 50 actions at 50 Hz (1 s); resampled onto a 30 Hz grid that is still 1 s, so
# at 1 Hz inference consecutive chunks would never overlap and Tail/Switch Gap would be
# undefined. The choice here: publish at 30 Hz with `resample.time_scale: 0.6`, so each of the
# policy's 50 actions lands on one 30 Hz tick (no interpolation) and a chunk spans 1.67 s, as
# in the report; the task runs at 0.6x speed, hence the 20 s time limit.
# Legato publishes at 50 Hz in the report and it does not say whether that resamples or replays
# faster; both readings run: `legato` (resampled onto 50 Hz, same speed as the others:
# time_scale 0.6) and `legato_fast` (the same 50 actions at 50 Hz: 5/3 times the others'
# speed, time_scale 1.0).
name: eval_paper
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
conditions: [small_purple, medium_red, large_pink]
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
