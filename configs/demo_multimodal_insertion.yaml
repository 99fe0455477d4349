# A flow policy trained on the multimodal insertion demonstrations (issue 14; which arm moves
# first is drawn per demonstration) on the MuJoCo ALOHA robot: synchronous execution, the
# latency chain off, model latency 0, virtual clock, state + peg/socket poses (no cameras).
# benchmarks/two_stage_multimodal.py trains the checkpoint; closed-loop success per sampler:
#   python benchmarks/closed_loop_success.py --config configs/demo_multimodal_insertion.yaml \
#       --checkpoint runs/two_stage_multimodal_long/ts_finetune/model.pt --conditions default \
#       --samplers two_stage euler10 euler2 --episodes 50
name: demo_multimodal_insertion
seed: 1000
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
    task: insertion
    conditions: [default]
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
  params: {checkpoint: runs/two_stage_multimodal_long/ts_finetune/model.pt, torch_threads: 1}
strategy:
  name: sync
sampler:
  name: two_stage
  params: {tau: 0.3, clip: 20.0}
