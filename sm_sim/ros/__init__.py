"""The ROS side of sm_sim that is not a node: a real arm's messages as plain values and back
(:mod:`.robot_io`), and the bridge's pairing run offline over a bag (:mod:`.robot_bag`). Shared by
the nodes in ``sm_sim/nodes/`` and by sm_learner's experiments (replay); the cores beside them
(``sm_sim/robot/``) import no rclpy."""
