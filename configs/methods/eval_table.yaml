# The quick table for issue 10's closing note: the eight methods exactly as configs/methods/
# runs them (publish 50 Hz, time_scale 0.6, the report's latencies and Table 3 rates, RTC's
# latency scaled by its guided step), on transfer cube, 3 cube conditions x 10 paired seeds
# (held-out scenes 1000..), virtual time:
#   rtvla eval configs/methods/eval_table.yaml --no-figures
# The training-based methods need checkpoints/methods/<name>.pt (the harness refuses to start
# without them). configs/eval_paper.yaml is the full comparison (30 Hz, both Legato readings).
name: methods_table
trials: 10
seed: 1000
baseline: sync
joint: left_j3
workers: 2
run: configs/methods/sync.yaml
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
    rates: {inference_hz: 3}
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
    model_latency: {kind: normal, ms: 123.4, std_ms: 12.4}
  - label: training_time_rtc
    paper: training_time_rtc
    strategy: {name: training_time_rtc, params: {max_delay: 9}}
    sampler: {name: euler, params: {steps: 10}}
    checkpoint: checkpoints/methods/training_time_rtc.pt
    rates: {inference_hz: 1}
    model_latency: {kind: normal, ms: 61.6, std_ms: 6.2}
  - label: legato
    paper: legato
    strategy: {name: legato, params: {ramp: 10}}
    sampler: {name: euler, params: {steps: 5}}
    checkpoint: checkpoints/methods/legato.pt
    rates: {inference_hz: 2}
    model_latency: {kind: normal, ms: 36.8, std_ms: 3.7}
  - label: vlash
    paper: vlash
    strategy: {name: vlash}
    sampler: {name: euler, params: {steps: 10}}
    checkpoint: checkpoints/methods/vlash.pt
    rates: {inference_hz: 2}
    model_latency: {kind: normal, ms: 61.6, std_ms: 6.2}
