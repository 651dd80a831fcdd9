# Robot config for sm-fake-arm (the stand-in arm), and the documented example of the format.
# sm-launch --robot sm_sim/robot/fake_arm.yaml    (README, "Connect your arm", is the reference)
name: fake_arm
joints:                          # the joints the agent moves, in the controller's order
  names: [joint1, joint2, joint3]
  low: [-3.14159, -3.14159, -3.14159]     # rad; babbling stays inside these limits
  high: [3.14159, 3.14159, 3.14159]
command:
  topic: /arm_controller/joint_trajectory   # or /arm_controller/commands with type: forward
  type: trajectory               # trajectory (JointTrajectory, one point) | forward (Float64MultiArray)
  time_from_start: 0.01          # s: how long the controller takes for each move (slow it down on a real arm)
joint_states:
  topic: /joint_states           # any joint order, extra joints ignored
sensation:
  topic: /scan
  type: LaserScan                # LaserScan | Image (rgb8, bgr8, mono8, 32FC3)
  size: 10                       # values per sensation (rays; 3 x pixels for an image)
  no_return: null                # value for an inf range (null: the scan's range_max)
settle:
  position_tolerance: 0.01       # rad, every joint (or a list, one per joint)
  velocity_threshold: 0.05       # rad/s
  settle_time: 0.002             # s the arm must stay within tolerance and slower than the threshold
  timeout: 2.0                   # s from a command to settled; else the command is discarded (counted)
  sensation_timeout: 0.5         # s from settled to a sensation stamped after it; else discarded
  silent_warning: 2.0            # s without any sensation before the bridge warns
ground_truth:                    # optional: the sensor's true position, for Q_p / Q_h only
  topic: /tip_position           # geometry_msgs/msg/PointStamped, paired like a sensation
  dims: 2
  held_out: 200                  # visited states held out of training as the evaluation set
probe:
  per_joint: 8                   # regular probe grid (without ground truth): 8 per joint
motor_state: command             # m of a transition: the command (default) or the measured mean
transitions_per_message: 50
