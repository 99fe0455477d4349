# The inference-time methods on the camera-only policies (issue 15): the report's comparison
# where the camera latency dominates (camera timestamp offset 17.7 ms + readout 32.8 ms, the
# driver's default latency chain, against 26.4 ms for joint feedback). Same protocol as
# configs/eval_paper.yaml (30 Hz, time_scale 0.6, the report's model latencies, paired seeds
# from 1000), three 128x128 cameras, no object poses: transfer cube's three conditions with
# checkpoints/default/transfer_cube_cameras.pt and insertion with insertion_cameras.pt.
# Training-time RTC, Legato and VLASH are left out: their checkpoints fine-tune the
# privileged state policy, and no camera fine-tunes of them exist yet.
#   rtvla eval configs/eval_cameras.yaml                    # prints wall time
#   rtvla eval configs/eval_cameras.yaml --set trials=1     # a quick run
name: eval_cameras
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
      cameras: [top, left_wrist, right_wrist]
      width: 128
      height: 128
      fps: 30
      privileged: false
  policy:
    name: flow
    params: {checkpoint: checkpoints/default/transfer_cube_cameras.pt, torch_threads: 1}
  strategy: {name: sync}
conditions:
- name: small_purple
  set:
    robot.params.conditions: [small_purple]
- name: medium_red
  set:
    robot.params.conditions: [medium_red]
- name: large_pink
  set:
    robot.params.conditions: [large_pink]
- name: insertion
  set:
    robot.params.task: insertion
    robot.params.conditions: [default]
    policy.params.checkpoint: checkpoints/default/insertion_cameras.pt
methods:
- label: sync
  strategy: {name: sync}
  sampler:
    name: euler
    params: {steps: 10}
  model_latency: {kind: normal, ms: 61.6, std_ms: 6.2}
- label: naive_async
  paper: naive_async
  strategy: {name: naive_async}
  sampler:
    name: euler
    params: {steps: 10}
  rates: {inference_hz: 1}
  model_latency: {kind: normal, ms: 61.6, std_ms: 6.2}
- label: temporal_ensembling
  strategy:
    name: temporal_ensembling
    params: {m: 0.01}
  sampler:
    name: euler
    params: {steps: 10}
  model_latency: {kind: normal, ms: 61.6, std_ms: 6.2}
- label: temporal_smoothing
  paper: temporal_smoothing
  strategy:
    name: temporal_smoothing
    params: {min_overlap: 8}
  sampler:
    name: euler
    params: {steps: 10}
  rates: {inference_hz: 3}
  model_latency: {kind: normal, ms: 61.6, std_ms: 6.2}
- label: rtc
  paper: rtc
  strategy:
    name: rtc
    params: {schedule: exp, beta: 5.0, guidance: vjp}
  sampler:
    name: euler
    params: {steps: 10}
  rates: {inference_hz: 3}
  model_latency: {kind: normal, ms: 123.4, std_ms: 12.4}
