"""The explorer's robot mode on the graph: what it sends a real arm, and when it stops sending.

Owned by the explorer node (``sm_sim/nodes/explorer.py``) when the world description comes from
the robot bridge. It publishes one move per command on the controller's topic: a
``JointTrajectory`` point (a rest-to-rest quintic within the limits, :class:`SafeMotion`), or for a
forward controller a stream of ``Float64MultiArray`` setpoints along that quintic at
``command.stream_rate`` (a forward controller jumps to each value it gets). It checks the
controller before the first command and after every pause (:class:`ControllerCheck`), and watches
that the arm follows (:class:`MotionWatch`), that the robot program runs (``safety.program_running``,
std_msgs/Bool) and the speed slider (``safety.speed_scaling``, std_msgs/Float64: its waits run on the
controller's time, so a low slider is slow, not a failure; 0 waits). When the arm does not follow
or the program stops it **pauses**: nothing more is sent until an explicit resume (the ``~/resume``
std_srvs/Trigger service, which ``sm-launch --resume`` calls), never on a timer; resuming checks the
controller and the start pose again and draws the next target from the measured pose. On a stop
it sends a hold that decelerates from the measured velocity within the limits, so the arm never
reverses.
"""
from __future__ import annotations

import collections
import time
from typing import Any, Callable, Optional

import numpy as np
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Bool, Float64
from std_srvs.srv import Trigger

from sm_msgs_py import topics

from sm_sim.robot.controller import FIX_OFF
from sm_sim.robot.motion import SafeMotion, setpoints
from sm_sim.robot.stop import PlannedMove, hold_for, stop_from
from sm_sim.robot.watch import ControllerClock, MotionWatch
from sm_sim.ros import robot_io
from sm_sim.ros.controller_check import ControllerCheck

# a state topic may be latched (transient local) or not: one reader of each kind matches either
STATE_QOS = (QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL),
             QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.BEST_EFFORT,
                        durability=DurabilityPolicy.VOLATILE))
RESUME_HINT = "resume with `sm-launch --resume` (or the explorer's ~/resume service) once it is safe"


class RobotCommander:
    def __init__(self, node: Any, desc: Any, command: dict, dry_run: bool, controller_check: bool,
                 controller_wait: float, rng: np.random.Generator, now: Callable[[], float]) -> None:
        self.node, self.desc, self.dry_run, self.now = node, desc, dry_run, now
        self.names = list(desc.joint_names)
        self.type = str(command.get("type", "trajectory"))
        self.topic = str(command["topic"])
        self.min_time = float(command.get("time_from_start", 1.0))
        self.tolerance = np.broadcast_to(np.asarray(command.get("start_tolerance") or 0.01, np.float64),
                                          (len(self.names),)).copy()
        self.stream_rate = float(command.get("stream_rate") or 100.0)
        self.motion = SafeMotion(desc.motor_low, desc.motor_high, command["max_velocity"],
                                 command.get("max_acceleration"), command.get("max_step"), self.min_time, rng)
        self.check = ControllerCheck(node, self.topic, self.names, self.type, controller_wait) if controller_check else None
        if not controller_check:
            node.get_logger().warning(f"controller_check is off: the controller behind {self.topic} is not checked "
                                      "(interface, joints, their order, its state)")
        self.controller_checked = not controller_check
        self.start_checked = False
        self.pose: Optional[np.ndarray] = None
        self.velocity: Optional[np.ndarray] = None
        self.pose_at = 0.0
        self.pose_lag = 0.0              # s the pose was already old when it arrived
        self._move: Optional[PlannedMove] = None      # the move in flight, as sent (for the hold)
        self._streamed = 0               # a forward move's setpoints published so far
        self.clock = ControllerClock(now())
        self.watch = MotionWatch(self.tolerance, self.names)
        self.paused = ""                 # why nothing is sent now ('' = running)
        self.pauses: collections.Counter = collections.Counter()
        self.resume_requested = False
        self.program_running: Optional[bool] = None
        self.holds_sent = 0
        self.sent = 0
        self._stream: collections.deque = collections.deque()
        self._final: Optional[np.ndarray] = None
        self.pub = None if dry_run else node.create_publisher(robot_io.command_class(self.type), self.topic,
                                                               topics.COMMAND_QOS)
        safety = command.get("safety") or {}
        self.scaling_unit = safety.get("speed_scaling_unit", "fraction")
        for key, cls, handler in (("program_running", Bool, self.on_program_running),
                                  ("speed_scaling", Float64, self.on_speed_scaling)):
            if safety.get(key):
                for qos in STATE_QOS:
                    node.create_subscription(cls, safety[key], node.guarded(safety[key], handler), qos)
        node.create_service(Trigger, "~/resume", self.on_resume)
        if self.type == "forward" and not dry_run:
            node.create_timer(1.0 / self.stream_rate, self.stream_tick)

    # ------------------------------------------------------------------ inputs
    def observe(self, pose: np.ndarray, velocity: Optional[np.ndarray], lag: float = 0.0) -> None:
        """The arm's measured pose (and velocity, when the bridge knows it), from the bridge's status;
        ``lag``: seconds the pose was already old on arrival (the bridge's ``pose_age`` plus the
        status's way; from an older bridge its joint-state backlog alone)."""
        self.pose, self.velocity, self.pose_at, self.pose_lag = pose, velocity, self.now(), max(0.0, float(lag))
        if self.start_checked:
            self.motion.observe(pose)
        now = self.now()
        reason = self.watch.observe(pose, now, self.clock.advance(now), lag)
        if reason:
            self.pause(reason, "no_motion")

    def on_program_running(self, msg: Bool) -> None:
        running = bool(msg.data)
        if self.program_running is not False and not running:
            self.pause("the robot program is not running (safety.program_running is false): a stop, a "
                       "protective stop or the pendant", "program_stopped")
        self.program_running = running

    def on_speed_scaling(self, msg: Float64) -> None:
        from sm_msgs_py.errors import ContractError
        v = float(msg.data)
        top = 100.0 if self.scaling_unit == "percent" else 1.0
        if not np.isfinite(v) or v < 0 or v > top * 1.001:
            raise ContractError("data", v, f"a speed scaling in {self.scaling_unit} must lie in [0, {top:g}]"
                                + (" (set safety.speed_scaling_unit: percent?)" if v > 1 and top == 1 else ""))
        self.clock.set_scaling(v / top, self.now())

    @property
    def scaling(self) -> float:
        return self.clock.scaling

    def controller_time(self) -> float:
        return self.clock.advance(self.now())

    # ------------------------------------------------------------------ pause and resume
    def pause(self, reason: str, kind: str) -> None:
        """Stop sending (no timer ends a pause): say why, count it, wait for an explicit resume."""
        if self.paused or self.dry_run:
            return
        self.paused = reason
        self.pauses[kind] += 1
        self._stream.clear()
        if self.type == "trajectory":
            self._move = None            # the arm does not follow its plan: a hold comes from the measurement
        self.watch.settled()
        self.node.get_logger().error(f"PAUSED: {reason}. Nothing more is sent to the arm; {RESUME_HINT}")

    def on_resume(self, _request: Any, response: Any) -> Any:
        if not self.paused:
            response.success, response.message = False, "not paused: nothing to resume"
            return response
        self.resume_requested = True
        self.restart_checks()              # the controller may have been switched, the arm jogged
        response.success = True
        response.message = "resuming: the controller and the start pose are checked again first"
        self.node.get_logger().warning(f"resume asked for ({self.paused}): checking the controller and the start pose")
        return response

    def try_resume(self) -> None:
        """After a resume request: the checks again; the next target from the measured pose."""
        if not self.resume_requested:
            return
        if self.program_running is False:
            self.resume_requested = False
            self.node.get_logger().error("resume refused: the robot program still does not run "
                                         "(safety.program_running is false); start it, then resume")
            return
        if not (self.check_controller() and self.check_start()):
            return
        reason = self.paused
        self.paused, self.resume_requested = "", False
        self.motion.last_target = None       # the arm may have been jogged: plan from where it is
        self.node.get_logger().warning(f"resumed after: {reason}")

    # ------------------------------------------------------------------ checks
    def restart_checks(self) -> None:
        self.controller_checked = self.check is None
        self.start_checked = False
        if self.check is not None:
            self.check.restart()

    def check_controller(self) -> bool:
        """The controller fits the config (None while it has not answered): refusals stop the node."""
        if self.controller_checked:
            return True
        verdict = self.check.poll()
        if verdict is None:
            return False
        if verdict and self.dry_run and self.check.controller is None:
            self.node.get_logger().warning(f"dry run: {verdict}")
        elif verdict:
            self.node.fail(f"refusing to {'resume' if self.resume_requested else 'start'}: {verdict}", 2)
            return False
        else:
            self.node.get_logger().info(f"controller {self.check.controller}: fits the config (joints, interface, state)")
        self.controller_checked = True
        return True

    def check_start(self) -> bool:
        """The arm's pose known and inside the box (before the first command and on resume)."""
        if self.start_checked:
            return True
        if self.pose is None:
            return False
        refusal = self.motion.check_start(self.pose, self.tolerance, self.names)
        if refusal:
            self.node.fail(f"refusing to {'resume' if self.resume_requested else 'start'}: {refusal}", 2)
            return False
        self.node.get_logger().info("start pose inside the box: " + ", ".join(
            f"{n}={v:.4f}" for n, v in zip(self.names, self.pose)))
        self.start_checked = True
        return True

    def blocked(self) -> str:
        """Why no command may go out now ('' when one may)."""
        if self.paused:
            self.try_resume()
            if self.paused:
                return f"paused: {self.paused} ({RESUME_HINT})"
        if self.scaling <= 0.0:
            return "the speed slider at 0 % (the controller holds; moves go on when it is raised)"
        if self._stream:
            return "the forward stream of the current move"
        return ""

    # ------------------------------------------------------------------ commands
    def send(self) -> str:
        """The next move: published (or printed in a dry run); returns its description."""
        start = self.pose.copy() if self.pose is not None else None
        move = self.motion.plan()
        text = (f"command {self.sent}: {self.type} on {self.topic}: "
                + ", ".join(f"{n}={v:.4f}" for n, v in zip(self.names, move.target)) + "; " + move.describe(self.names))
        if self.type == "forward":   # (the pose is known before any real command; a dry run may not know it)
            stream = setpoints(start if start is not None else move.target, move.target, move.duration, self.stream_rate)
            text += f"; streamed as {len(stream)} setpoints at {self.stream_rate:g} Hz"
        now = self.now()
        self.watch.sent(self.sent, start, move.target, move.duration, now, self.controller_time())
        self.sent += 1
        if start is not None:
            self._move = PlannedMove.rest_to_rest(start, move.target, move.duration, self.controller_time())
            self._streamed = 0
        if self.dry_run:
            return text
        if self.type == "forward":
            self._stream.extend(stream[:-1])
            self._final = move.target        # the last setpoint is the command the bridge samples
        else:
            self.pub.publish(robot_io.encode_command(move.target, self.names, "trajectory", move.duration))
        return text

    def stream_tick(self) -> None:
        """One setpoint per tick (forward controllers); the last one, the target, is the command."""
        if not self._stream and self._final is None:
            return
        if self.paused:
            return
        if self._stream:
            self.pub.publish(robot_io.encode_setpoint(self._stream.popleft(), self.names))
        else:
            self.pub.publish(robot_io.encode_command(self._final, self.names, "forward"))
            self._final = None
        self._streamed += 1

    def settled(self) -> None:
        self.watch.settled()

    def hold(self) -> None:
        """On any stop: decelerate within the limits from where the arm is when the hold arrives,
        never reversing (:mod:`sm_sim.robot.stop`). Nothing when this run never commanded the arm:
        a hold would be a command of its own, to an arm someone else may be moving (a refused or
        inactive controller never gets one)."""
        if self.dry_run or self.pub is None or self.sent == 0:
            return
        stop = self._stop()
        if stop is None:
            return       # nothing was ever sent, and the pose is unknown
        (point, duration, how), start = stop
        point = np.clip(point, self.motion.low, self.motion.high)
        try:
            if self.type == "trajectory":
                self.pub.publish(robot_io.encode_hold(point, self.names, duration))
            else:
                for p in setpoints(start[0], point, duration, self.stream_rate, start[1], start[2])[:-1]:
                    self.pub.publish(robot_io.encode_setpoint(p, self.names))
                    time.sleep(1.0 / self.stream_rate)
                self.pub.publish(robot_io.encode_hold_setpoint(point, self.names))
            self.holds_sent += 1
            self.pub.wait_for_all_acked(_duration(1.0))
            self.node.get_logger().info(f"hold sent to {self.topic}: stop at {np.round(point, 4).tolist()} "
                                        f"in {duration:.2f} s ({how}, within the limits)")
        except Exception as exc:  # noqa: BLE001 - best effort at shutdown, said so
            self.node.get_logger().error(f"could not send the hold to {self.topic}: {exc}")

    def _stop(self) -> Optional[tuple[tuple[np.ndarray, float, str], tuple]]:
        """((point, seconds, how), the state it starts from) of the hold, or None when nothing is known.
        A forward controller is where the last setpoint put it: the stream's plan at that tick
        (at rest after a pause or the stream's end). A trajectory controller: from the move in
        flight and the measured pose, aged by the time since it came and its age on arrival."""
        amax, vmax = self.motion.max_acceleration, self.motion.max_velocity
        if self.type == "forward":
            if self._move is None:
                return None
            p, v, a = self._move.state(self._streamed / self.stream_rate)
            if self.paused or (not self._stream and self._final is None):
                v, a = np.zeros_like(p), np.zeros_like(p)            # the stream ended, or a pause cut it
            point, duration = stop_from((p, v, a), amax, vmax)
            return (point, duration, "from the stream's last setpoint"), (p, v, a)
        pose = self.pose if self.pose is not None else self.motion.last_target
        if pose is None:
            return None
        scaling = self.scaling
        age = (min(max(self.now() - self.pose_at, 0.0), 10.0) + min(self.pose_lag, 10.0)) * scaling
        vel = (self.velocity / scaling if self.velocity is not None and scaling > 0 else None)  # the controller's time
        return hold_for(self._move, self.controller_time(), pose, vel, age, self.tolerance, amax, vmax), None

    def counters(self) -> dict[str, float]:
        out = {"dry_run": float(self.dry_run), "holds_sent": self.holds_sent, "paused": float(bool(self.paused)),
               "pauses": sum(self.pauses.values()), "speed_scaling": self.scaling}
        out.update({f"pause.{k}": v for k, v in self.pauses.items()})
        return out


def _duration(seconds: float):
    from rclpy.duration import Duration
    return Duration(seconds=seconds)


__all__ = ["RobotCommander", "FIX_OFF"]
