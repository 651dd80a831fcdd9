# Robot config for sm-fake-arm (the stand-in arm), and the documented example of the format.
# sm-launch --robot sm_sim/robot/fake_arm.yaml    (README, "Connect your arm", is the reference)
# The speeds and times here suit the stand-in arm ONLY (it has no mass and cannot hit anything):
# for a real arm start from sm_sim/robot/example_arm.yaml, whose values are safe.
name: fake_arm
joints:                          # the joints the agent moves, in the controller's order
  names: [joint1, joint2, joint3]
  low: [-3.14159, -3.14159, -3.14159]     # rad; babbling stays inside these limits
  high: [3.14159, 3.14159, 3.14159]
  max_velocity: 20.0             # rad/s per joint (one number or a list): no move is faster (real arm: 10 % of its limit)
  max_acceleration: 400.0        # rad/s^2 (optional)
  continuous: []                 # joints without limits, compared by the shortest angle
command:
  topic: /arm_controller/joint_trajectory   # or /arm_controller/commands with type: forward
  type: trajectory               # trajectory (JointTrajectory, one point) | forward (Float64MultiArray)
  time_from_start: 0.01          # s: the shortest move; each move takes what max_velocity/max_acceleration ask
  # max_step: 0.5                # rad: the largest change of a joint in one move (required with type: forward)
joint_states:
  topic: /joint_states           # any joint order, extra joints ignored
  stamp_source: header           # header | arrival (for a driver that leaves the stamps at zero)
  stamp_bound: 0.005             # s: joints split over several messages are merged within this
sensation:
  topic: /scan
  type: LaserScan                # LaserScan | Image (rgb8, bgr8, mono8, 32FC3)
  size: 10                       # values per sensation (rays; 3 x pixels for an image)
  no_return: null                # value for an inf range (null: the scan's range_max)
  stamp_source: header           # header | arrival
  latency: 0.0                   # s between capture and stamp (a camera stamping at publish time)
  invalid_rays: {nan: reject, below_min: reject, above_max: no_return}   # reject | zero | no_return | min | keep
  buffer_mb: 256                 # bound of the sensations buffered while a command is in progress
settle:
  position_tolerance: 0.01       # rad, every joint (or a list, one per joint)
  velocity_threshold: 0.05       # rad/s (or a list), judged over the hold window
  settle_time: 0.002             # s the arm must stay within tolerance and still (position-only joints: >= 0.05)
  timeout: 2.0                   # s from a command to settled; else the command is discarded (counted)
  sensation_timeout: 0.5         # s from settled to a sensation stamped after it; else discarded
  silent_warning: 2.0            # s without any sensation before the bridge warns
clock:
  max_skew: 0.25                 # s: sensor and joint-state clocks differing more fail samples as clock_skew
  latency_drift: 0.1             # s: a stream's latency (arrival - stamp) changing more gives a warning
ground_truth:                    # optional: the sensor's true position, for Q_p / Q_h only
  topic: /tip_position           # geometry_msgs/msg/PointStamped, paired like a sensation
  dims: 2
  held_out: 200                  # visited states held out of training as the evaluation set
probe:
  per_joint: 8                   # regular probe grid (without ground truth): 8 per joint
motor_state: command             # m of a transition: the command (default) or the measured mean
transitions_per_message: 50
