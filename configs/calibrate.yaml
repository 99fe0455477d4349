# The report's sec. 3.1 latency calibration on the MuJoCo ALOHA driver, its default latency
# chain (the report's Table 1). The calibration scene adds a time-code display in front of each
# camera and a green marker on the left gripper; the left waist moves +-0.15 rad at 0.5, 1 and
# 2 Hz. Estimates come from images and reported stamps only.
#   rtvla calibrate configs/calibrate.yaml               # writes runs/calibrate/calibration.json
name: calibrate
robot:
  name: mujoco_aloha
  params:
    task: transfer_cube
    cameras: [top, left_wrist, right_wrist]
    width: 320
    height: 240
    fps: 30
joint: left_waist
amplitude_rad: 0.15
frequencies_hz: [0.5, 1.0, 2.0]
seconds_per_frequency: 4.0
settle_s: 1.0
rest_s: 1.0
static_s: 1.5
command_hz: 50
observation_hz: 50
out_dir: runs/calibrate
