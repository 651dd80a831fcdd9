"""What a stand-in arm (``sm-fake-arm``, ``sm-mujoco-arm``) shows the graph, as ros2_control and a
real driver show it, so the project's checks meet what a real arm does on its first day.

* The controller is a node of its own, named after it (``/arm_controller``), declaring what the
  real one declares and nothing more: joint_trajectory_controller's ``joints``,
  ``command_interfaces``, ``state_interfaces``, ``interpolation_method`` (``controller_type:
  trajectory``, it subscribes ``/<controller>/joint_trajectory``), or forward_command_controller's
  ``joints`` and ``interface_name`` (``forward``, ``/<controller>/commands``). Like ros2_control it
  offers no lifecycle services unless ``lifecycle_services`` asks for them.
* ``protective_stop_after`` N: after its N-th command the controller is deactivated for
  ``protective_stop_duration`` s (ur_robot_driver's controller stopper on a protective stop): it
  drops every command meanwhile, joint states go on, ``program_running`` reads false; then it is
  active again, as when the operator clears the stop and presses play.
* ``speed_scaling`` (0..1, settable while running): moves stretch by it, and it is published as
  ``/speed_scaling_state_broadcaster/speed_scaling`` (std_msgs/Float64, a fraction).
* ``late_start`` s: the controller appears only that long after the arm's node.
* ``start_inactive``: the controller is loaded inactive (ur_robot_driver's, until the program runs).
* ``/io_and_status_controller/robot_program_running`` (std_msgs/Bool, latched) tells whether the
  "robot program" runs.
"""
from __future__ import annotations

from typing import Any, Callable, Sequence

from geometry_msgs.msg import PointStamped
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState, LaserScan
from std_msgs.msg import Bool, Float64, Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from sm_msgs_py import topics

PROGRAM_RUNNING_TOPIC = "/io_and_status_controller/robot_program_running"
SPEED_SCALING_TOPIC = "/speed_scaling_state_broadcaster/speed_scaling"
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def declare_stand_in_parameters(node: Any) -> dict:
    """The stand-in controller's parameters, declared on the arm's node (one table for both arms)."""
    p = node.param
    return {
        "controller": str(p("controller", "arm_controller", "controller name: its node, /<controller>/joint_trajectory "
                                                            "or /<controller>/commands")),
        "controller_type": str(p("controller_type", "trajectory", "joint_trajectory_controller (trajectory) or "
                                 "forward_command_controller (forward)", choices=("trajectory", "forward"))),
        "command_interfaces": list(p("command_interfaces", ["position"], "trajectory controller: its command "
                                     "interfaces (position, velocity, effort)")),
        "interface_name": str(p("interface_name", "position", "forward controller: its interface")),
        "interpolation_method": str(p("interpolation_method", "splines", "trajectory controller: splines or none",
                                      choices=("splines", "none"))),
        "lifecycle_services": bool(p("lifecycle_services", False, "offer <controller>/get_state (ros2_control "
                                     "controllers do not)")),
        "protective_stop_after": int(p("protective_stop_after", 0, "deactivate the controller after this many "
                                       "commands (0: never), as a protective stop does", low=0)),
        "protective_stop_duration": float(p("protective_stop_duration", 15.0, "seconds the controller stays "
                                            "inactive after a protective stop", low=0.0)),
        "start_inactive": bool(p("start_inactive", False, "load the controller inactive, as ur_robot_driver loads "
                                 "its trajectory controller until the robot program runs (it drops commands)")),
        "late_start": float(p("late_start", 0.0, "seconds after the node's start before the controller appears",
                              low=0.0, high=3600.0)),
        "publish_program_running": bool(p("publish_program_running", True,
                                          f"publish {PROGRAM_RUNNING_TOPIC} (std_msgs/Bool)")),
    }


class ArmInterface:
    """The stand-in's face on the graph: the controller (a node of its own, appearing after
    ``late_start``), /joint_states, the sensor's topics and the scene's translations. The arm's own
    node gets the commands the active controller passes on (``on_trajectory`` / ``on_forward``)."""

    def __init__(self, node: Any, joint_names: Sequence[str], on_trajectory: Callable, on_forward: Callable,
                 options: dict, on_scaling: Callable[[float], None] | None = None) -> None:
        self.node, self.names, self.opts = node, list(joint_names), options
        self.on_trajectory, self.on_forward, self.on_scaling = on_trajectory, on_forward, on_scaling
        controller = options["controller"]
        self.joint_states = node.create_publisher(JointState, topics.ROBOT_JOINT_STATES, topics.COMMAND_QOS)
        self.scan = node.create_publisher(LaserScan, topics.ROBOT_SCAN, topics.SENSOR_QOS)
        self.tip = node.create_publisher(PointStamped, topics.ROBOT_TIP, topics.SENSOR_QOS)
        self.scene = node.create_publisher(PointStamped, topics.ROBOT_SCENE, topics.HISTORY_QOS)
        self.program = (node.create_publisher(Bool, PROGRAM_RUNNING_TOPIC, LATCHED)
                        if options["publish_program_running"] else None)
        self.scaling_pub = node.create_publisher(Float64, SPEED_SCALING_TOPIC, topics.COMMAND_QOS)
        self.trajectory_topic = topics.controller_topic(controller, "trajectory")
        self.forward_topic = topics.controller_topic(controller, "forward")
        self.type = options["controller_type"]
        self.command_topic = self.trajectory_topic if self.type == "trajectory" else self.forward_topic
        self.active = not options["start_inactive"]
        self.commands = self.dropped = 0
        self.scaling = 1.0
        self._reactivate_at = None
        self.controller_node = None
        self._set_program(self.active)
        node.create_timer(0.1, self._tick)
        if options["late_start"] > 0:
            self._late = node.create_timer(options["late_start"], self._start_late)
        else:
            self._create_controller()

    def _start_late(self) -> None:
        self._late.cancel()
        self._create_controller()
        self.node.executor.add_node(self.controller_node)
        self.node.get_logger().info(f"controller {self.opts['controller']} up, {self.opts['late_start']:g} s late")

    def _create_controller(self) -> None:
        import rclpy
        o = self.opts
        node = rclpy.create_node(o["controller"], namespace=self.node.get_namespace(), context=self.node.context)
        node.declare_parameter("joints", self.names)
        if self.type == "trajectory":
            node.declare_parameter("command_interfaces", o["command_interfaces"])
            node.declare_parameter("state_interfaces", ["position", "velocity"])
            node.declare_parameter("interpolation_method", o["interpolation_method"])
            node.create_subscription(JointTrajectory, self.trajectory_topic,
                                     self.node.guarded(self.trajectory_topic, self._command), topics.COMMAND_QOS)
        else:
            node.declare_parameter("interface_name", o["interface_name"])
            node.create_subscription(Float64MultiArray, self.forward_topic,
                                     self.node.guarded(self.forward_topic, self._command), topics.COMMAND_QOS)
        if o["lifecycle_services"]:
            from lifecycle_msgs.msg import State
            from lifecycle_msgs.srv import GetState

            def get_state(_request, response):
                response.current_state = (State(id=State.PRIMARY_STATE_ACTIVE, label="active") if self.active
                                          else State(id=State.PRIMARY_STATE_INACTIVE, label="inactive"))
                return response
            node.create_service(GetState, f"{node.get_name()}/get_state", get_state)
        self.controller_node = node
        self.node.extra_nodes.append(node)

    def _command(self, msg: Any) -> None:
        if not self.active:
            self.dropped += 1           # an inactive controller drops topic commands silently
            return
        self.commands += 1
        (self.on_trajectory if isinstance(msg, JointTrajectory) else self.on_forward)(msg)
        stop_after = self.opts["protective_stop_after"]
        if stop_after and self.commands == stop_after:
            self.active = False
            self._reactivate_at = self.node.now_ns() + int(self.opts["protective_stop_duration"] * 1e9)
            self._set_program(False)
            self.node.get_logger().warning(f"protective stop after command {self.commands}: the controller is "
                                           f"inactive for {self.opts['protective_stop_duration']:g} s")

    def _tick(self) -> None:
        if self._reactivate_at is not None and self.node.now_ns() >= self._reactivate_at:
            self._reactivate_at, self.active = None, True
            self._set_program(True)
            self.node.get_logger().warning("protective stop cleared: the controller is active again")
        self.scaling_pub.publish(Float64(data=float(self.scaling)))

    def _set_program(self, running: bool) -> None:
        if self.program is not None:
            self.program.publish(Bool(data=running))

    def set_scaling(self, value: float) -> None:
        self.scaling = min(max(float(value), 0.0), 1.0)
        if self.on_scaling is not None:
            self.on_scaling(self.scaling)
        self.scaling_pub.publish(Float64(data=self.scaling))
