# Robot config for sm-mujoco-arm: the mujoco_arm world's 4-joint arm under MuJoCo dynamics
# (position actuators, gravity, damping: it lags, overshoots, sags and settles).
# sm-launch --robot sm_sim/robot/mujoco_arm.yaml    (format: sm_sim/robot/fake_arm.yaml, README)
# Settle values measured with sm_sim.worlds.mujoco_robot.settle_statistics (tests/test_sim_mujoco.py):
# a babbling quintic move (1-3.6 s at these limits) settles within 0.1 s of its end; the shoulder and elbow sag up to
# 0.026 / 0.021 rad under gravity, so their tolerances are wider than the yaw's.
name: mujoco_arm
joints:
  names: [joint1, joint2, joint3, joint4]
  low: [-3.14159265, -1.57079633, -2.6, -2.6]     # rad: the model's joint limits
  high: [3.14159265, 1.57079633, 2.6, 2.6]
  max_velocity: [3.0, 3.0, 4.0, 5.0]               # rad/s: a whole-range yaw move takes ~3.9 s
  max_acceleration: [6.0, 6.0, 8.0, 10.0]          # rad/s^2
command:
  topic: /arm_controller/joint_trajectory          # or /arm_controller/commands with type: forward
  type: trajectory
  time_from_start: 0.5                             # s: the shortest move
joint_states:
  topic: /joint_states
sensation:
  topic: /scan
  type: LaserScan
  size: 16                                         # the world's n_rays
  no_return: null
  invalid_rays:
    nan: reject                                    # NaN: the tip is outside the room or inside an object
settle:
  position_tolerance: [0.01, 0.04, 0.03, 0.02]     # rad: yaw, shoulder (sags), elbow (sags), wrist
  velocity_threshold: 0.05                         # rad/s
  settle_time: 0.05                                # s within tolerance and slower than the threshold
  timeout: 8.0                                     # s: ~2x the longest move (3.9 s) plus the lag
  sensation_timeout: 0.5
  silent_warning: 2.0
ground_truth:
  topic: /tip_position                             # the tip in the base frame (x, y, z)
  dims: 3
  held_out: 200
probe:
  per_joint: 6                                     # 6^4 = 1296 probe states, as the world's probe grid
motor_state: command
transitions_per_message: 50
