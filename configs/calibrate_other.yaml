# The calibration of configs/calibrate.yaml against another injected latency set (every
# component changed), to show the estimates follow what is injected.
#   rtvla calibrate configs/calibrate_other.yaml
name: calibrate_other
robot:
  name: mujoco_aloha
  params:
    task: transfer_cube
    cameras: [top, left_wrist, right_wrist]
    width: 320
    height: 240
    fps: 30
    latency:
      camera_offset: {kind: normal, mean_ms: 40.0, std_ms: 4.0}
      camera_readout: {kind: normal, mean_ms: 12.0, std_ms: 2.0}
      proprio: {kind: normal, mean_ms: 45.0, std_ms: 5.0}
      command: {kind: normal, mean_ms: 35.0, std_ms: 6.0}
joint: left_waist
amplitude_rad: 0.15
frequencies_hz: [0.5, 1.0, 2.0]
seconds_per_frequency: 4.0
settle_s: 1.0
rest_s: 1.0
static_s: 1.5
command_hz: 50
observation_hz: 50
out_dir: runs/calibrate_other
