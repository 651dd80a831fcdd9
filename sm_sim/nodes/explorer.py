"""Explorer node: random motor commands, uniform over the ranges the world description gives.

It reads the motor space from the latched world description (joint names, ranges and, for a
lattice motor space such as the discrete world's, the lattice values) and keeps no copy of
it in its own configuration. Flow control (:class:`FlowControl`): it never has more than
``window`` command messages in flight, counting what the simulator reports as processed, so a
reliable subscriber's queue never overflows and no command is lost; it recovers when the
simulator restarts (its counters go back) or a command message is lost (no acknowledgement for
``ack_timeout`` s). It sends nothing before its command publisher has matched ``subscribers``
readers (the simulator, and the recorder when there is one), so the bag holds every command.
It stops once the simulator reports ``transitions`` valid transitions (0: never) and then exits
if asked.

Robot mode (when the world description comes from the robot bridge, ``sm-robot``, and names a
command topic): it babbles uniformly inside the configured joint limits and publishes one
``JointTrajectory`` (one point, ``time_from_start`` set) or ``Float64MultiArray`` per command on
the arm's controller topic, with one command in flight: the next goes out only when the bridge
reports the previous one settled or timed out. ``dry_run`` prints the commands instead of
sending them (nothing reaches the arm).
"""
from __future__ import annotations

import math
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from std_msgs.msg import Float32MultiArray, String

from sm_msgs_py import codecs, topics
from sm_msgs_py.errors import ContractError
from sm_msgs_py.node import Latched, SmNode, run

from sm_sim.nodes import robot_io


COUNTERS = ("messages", "commands", "attempted", "valid")


class FlowControl:
    """Commands in flight, from the simulator's processed counters (pure; no ROS).

    The simulator's counters are totals since *its* start; here they are totals of this run:
    when they go back (a restarted simulator) the last values are added to a base, and
    whatever was in flight is taken as gone. When nothing is acknowledged for ``ack_timeout``
    seconds while messages are in flight, those are presumed lost and the window opens again;
    a later acknowledgement that shows they were only late moves the estimate back.
    """

    def __init__(self, window: int, ack_timeout: float = 5.0) -> None:
        self.window = max(1, int(window))
        self.ack_timeout = float(ack_timeout)
        self.sent_messages = 0
        self.sent_commands = 0
        self.sim = dict.fromkeys(COUNTERS, 0)    # latest report of the current simulator
        self.base = dict.fromkeys(COUNTERS, 0)   # totals of the simulators before it
        self.lost_messages = 0                   # presumed lost (lost commands: lost_commands)
        self.lost_commands = 0
        self.restarts = 0
        self.seen = False
        self._last_ack = None  # (messages acknowledged, time)
        self._commands_per_message: list[int] = []

    def total(self, key: str) -> int:
        return self.base[key] + self.sim[key]

    @property
    def acknowledged(self) -> int:
        return self.total("messages") + self.lost_messages

    @property
    def in_flight(self) -> int:
        return max(0, self.sent_messages - self.acknowledged)

    @property
    def commands_in_flight(self) -> int:
        return max(0, self.sent_commands - self.total("commands") - self.lost_commands)

    def report(self, values: dict[str, int], now: float) -> str:
        """Take one simulator status; returns a warning to log ('' when all is well)."""
        warning = ""
        if self.seen and values["messages"] < self.sim["messages"]:
            self.restarts += 1
            gone = self.in_flight
            self.lost_messages += gone
            self.lost_commands += self.commands_in_flight
            for k in COUNTERS:
                self.base[k] += self.sim[k]
            self.sim = dict.fromkeys(COUNTERS, 0)
            warning = (f"the simulator restarted (its counters went back to {values['messages']} messages); "
                       f"{gone} message(s) in flight taken as lost, flow control rebased")
        self.sim = {k: int(values[k]) for k in COUNTERS}
        self.seen = True
        # late acknowledgements of messages presumed lost: give the estimate back
        over = self.total("messages") + self.lost_messages - self.sent_messages
        if over > 0 and self.lost_messages:
            back = min(over, self.lost_messages)
            self.lost_messages -= back
        over_c = self.total("commands") + self.lost_commands - self.sent_commands
        if over_c > 0 and self.lost_commands:
            self.lost_commands -= min(over_c, self.lost_commands)
        if self._last_ack is None or self.acknowledged != self._last_ack[0]:
            self._last_ack = (self.acknowledged, now)
        return warning

    def sent(self, commands: int, now: float) -> None:
        if self.in_flight == 0:
            self._last_ack = (self.acknowledged, now)  # the acknowledgement clock starts with the first in flight
        self.sent_messages += 1
        self.sent_commands += commands

    def check_timeout(self, now: float) -> str:
        """Presume the messages in flight lost when none was acknowledged for ``ack_timeout`` s."""
        if not self.in_flight or self._last_ack is None or now - self._last_ack[1] < self.ack_timeout:
            return ""
        gone, gone_c = self.in_flight, self.commands_in_flight
        self.lost_messages += gone
        self.lost_commands += gone_c
        self._last_ack = (self.acknowledged, now)
        return (f"no acknowledgement from the simulator for {self.ack_timeout:.1f} s: {gone} command message(s) "
                f"presumed lost, window reopened")

    def can_send(self) -> bool:
        return self.in_flight < self.window

    def needed(self, target: int) -> int:
        """Commands still needed for ``target`` valid transitions if every pair in flight is valid."""
        half_pair = self.sim["commands"] - 2 * self.sim["attempted"]  # a first half awaiting its second
        return 2 * (target - self.total("valid")) - self.commands_in_flight - half_pair



class MotorSampler:
    """Uniform draws over a world description's motor space (box or lattice)."""

    def __init__(self, desc: codecs.WorldDescription, rng: np.random.Generator) -> None:
        self.low = np.asarray(desc.motor_low)
        self.high = np.asarray(desc.motor_high)
        values = desc.parameters.get("motor_values")
        self.values = [np.asarray(v, dtype=np.float64) for v in values] if values else None
        self.rng = rng

    def sample(self, n: int) -> np.ndarray:
        if self.values is None:
            return self.rng.uniform(self.low, self.high, size=(n, self.low.size))
        return np.stack([v[self.rng.integers(0, v.size, size=n)] for v in self.values], axis=1)

    def sample_float32(self, n: int) -> np.ndarray:
        """Draws as float32 (the batch topic's type), kept inside the range after rounding."""
        m = self.sample(n).astype(np.float32)
        lo, hi = self.low.astype(np.float32), self.high.astype(np.float32)
        lo = np.where(lo < self.low, np.nextafter(lo, np.float32(np.inf)), lo)
        hi = np.where(hi > self.high, np.nextafter(hi, np.float32(-np.inf)), hi)
        return np.clip(m, lo, hi)


class ExplorerNode(SmNode):
    def __init__(self) -> None:
        super().__init__("sm_explorer")
        self.seed = int(self.param("seed", 1, "seed of the motor command draws", low=0))
        self.rate = float(self.param("rate", 0.0, "motor commands per second; 0 = as fast as the graph takes them",
                                     low=0.0, high=1e9, on_change=self._set_rate))
        per = int(self.param("commands_per_message", 100,
                             "commands per message: 1 = one JointState each, K>1 = batches of K (even)",
                             low=1, high=100_000))
        self.per_message = per if per <= 1 else per + per % 2
        self.window = int(self.param("window", 20, "most command messages in flight (sent, not yet processed)",
                                     low=1, high=10_000, on_change=self._set_window))
        ack_timeout = float(self.param("ack_timeout", 5.0, "seconds without acknowledgement before the commands "
                                       "in flight are presumed lost and the window reopens", low=0.1, high=3600.0))
        self.subscribers = int(self.param("subscribers", 1, "command readers to match before sending "
                                          "(the simulator, plus the recorder when there is one)", low=1, high=1000))
        self.target = int(self.param("transitions", 0, "stop after this many valid transitions (0: never stop)",
                                     low=0))
        self.exit_when_done = bool(self.param("exit_when_done", True, "exit once the target is reached"))
        self.dry_run = bool(self.param("dry_run", False, "robot mode: print the commands, send nothing to the arm"))
        self.command_subscribers = int(self.param(
            "command_subscribers", 2, "robot mode: subscribers the command topic needs before the first command "
            "(the arm's controller and the bridge, and a recorder)", low=1))
        self.robot: dict | None = None        # the bridge's command settings: robot mode
        self.pub_robot = None
        self.desc: codecs.WorldDescription | None = None
        self.sampler: MotorSampler | None = None
        self.flow = FlowControl(self.window, ack_timeout)
        self.world = Latched(self, topics.WORLD_DESCRIPTION.name)
        self._budget = 0.0
        self._last_tick = time.monotonic()
        self.done = False
        self._finish_at = 0.0
        self.pub_single = self.create_publisher(JointState, topics.MOTOR_COMMAND.name, topics.STREAM_QOS)
        self.pub_batch = self.create_publisher(Float32MultiArray, topics.MOTOR_COMMAND_BATCH.name, topics.STREAM_QOS)
        self.create_subscription(String, topics.WORLD_DESCRIPTION.name,
                                 self.guarded(topics.WORLD_DESCRIPTION.name, self.on_world), topics.LATCHED_QOS)
        self.create_subscription(DiagnosticArray, topics.SIMULATOR_STATUS.name,
                                 self.guarded(topics.SIMULATOR_STATUS.name, self.on_sim_status),
                                 topics.SIMULATOR_STATUS.qos)
        self.create_timer(0.004, self.tick)

    def _set_rate(self, value: float) -> None:  # ros2 param set /sm_explorer rate 50
        self.rate = float(value)

    def _set_window(self, value: int) -> None:
        if self.robot is None:  # a real arm keeps one command in flight whatever is asked
            self.window = int(value)
            self.flow.window = max(1, int(value))

    def on_world(self, msg: String) -> None:
        desc = codecs.decode_world_description(msg)
        if self.world.offer(desc) and self.desc is None:
            self.desc = desc
            self.sampler = MotorSampler(desc, np.random.default_rng(self.seed))
            command = desc.parameters.get("command")
            if isinstance(command, dict) and command.get("topic"):
                self._robot_mode(command)
            self.get_logger().info(f"exploring {desc.world}: joints {list(desc.joint_names)}, "
                                   f"target {self.target or 'unbounded'} transitions")

    def _robot_mode(self, command: dict) -> None:
        ctype = str(command.get("type", "trajectory"))
        if ctype not in robot_io.COMMAND_CLASSES:
            raise ContractError("parameters.command.type", ctype, f"must be one of {', '.join(robot_io.COMMAND_CLASSES)}")
        self.robot = {"topic": str(command["topic"]), "type": ctype,
                      "time_from_start": float(command.get("time_from_start", 1.0))}
        self.per_message, self.window = 1, 1      # one command in flight
        # the bridge reports each command settled or timed out: never presume one lost and overlap
        self.flow.window, self.flow.ack_timeout = 1, float("inf")
        if self.dry_run:
            if self.rate <= 0:
                self.rate = 2.0
            self.get_logger().info(f"DRY RUN: commands for {self.robot['topic']} are printed, not sent")
        else:
            self.pub_robot = self.create_publisher(robot_io.command_class(ctype), self.robot["topic"], topics.COMMAND_QOS)
        self.get_logger().info(f"robot mode: {ctype} commands on {self.robot['topic']}, one in flight, "
                               f"time_from_start {self.robot['time_from_start']}s")

    def _send_robot(self, motor: np.ndarray) -> None:
        r = self.robot
        if self.dry_run:
            self.get_logger().info(f"dry run: command {self.sent_commands}: {r['type']} on {r['topic']}: "
                                   + ", ".join(f"{n}={v:.4f}" for n, v in zip(self.desc.joint_names, motor)))
            return
        self.pub_robot.publish(robot_io.encode_command(motor, self.desc.joint_names, r["type"], r["time_from_start"]))

    def on_sim_status(self, msg: DiagnosticArray) -> None:
        v = codecs.decode_metrics(msg, required=COUNTERS)
        for k in COUNTERS:
            if not (math.isfinite(v[k]) and 0 <= v[k] < 2**53):
                raise ContractError(f"values[{k}]", v[k], "not a finite non-negative count")
        warning = self.flow.report({k: int(v[k]) for k in COUNTERS}, time.monotonic())
        if warning:
            self.get_logger().warning(warning)
        if self.robot is not None and not self.dry_run and not self.done:
            self.tick()  # one command in flight: send the next as soon as the bridge reports this one

    @property
    def sent_messages(self) -> int:
        return self.flow.sent_messages

    @property
    def sent_commands(self) -> int:
        return self.flow.sent_commands

    @property
    def sim_valid(self) -> int:
        return self.flow.total("valid")

    def counters(self) -> dict[str, float]:
        f = self.flow
        return {"sent_messages": f.sent_messages, "sent_commands": f.sent_commands,
                "acknowledged": f.total("messages"), "valid": f.total("valid"), "in_flight": f.in_flight,
                "presumed_lost": f.lost_messages, "simulator_restarts": f.restarts}

    def _publisher(self):
        if self.robot is not None:
            return self.pub_robot
        return self.pub_batch if self.per_message > 1 else self.pub_single

    def waiting_for(self) -> str:
        if self.done:
            return ""
        if self.sampler is None:
            return "world description (world_description)"
        if self.robot is not None and self.dry_run:
            return ""
        if not self.flow.seen:
            return "simulator status (simulator/status)"
        need = self.command_subscribers if self.robot is not None else self.subscribers
        matched = self._publisher().get_subscription_count()
        if matched < need:
            return f"command readers ({matched}/{need} matched)"
        if not self.flow.can_send():
            return f"the simulator to process commands ({self.flow.in_flight} message(s) in flight)"
        return ""

    def tick(self) -> None:
        if self.done:
            # Exit a moment after the target, once someone listens to the final counters (a
            # short-lived explorer may end before discovery has matched its /diagnostics).
            now = time.monotonic()
            listened = self._diag_pub.get_subscription_count() > 0
            if self.exit_when_done and now >= self._finish_at and (listened or now >= self._finish_at + 3):
                self.finish(0)  # run() publishes the final counters and waits for their acknowledgement
            return
        if self.sampler is None:
            return
        if self.robot is not None and self.dry_run:
            self._tick_dry_run()
            return
        if not self.flow.seen:
            return
        # a status from the simulator does not prove our command publisher has matched yet, and
        # the recorder must have matched too, or the bag would miss the first commands
        if self.robot is not None:
            if self.pub_robot.get_subscription_count() < self.command_subscribers:
                return
        elif self._publisher().get_subscription_count() < self.subscribers:
            return
        now = time.monotonic()
        warning = self.flow.check_timeout(now)
        if warning:
            self.get_logger().warning(warning)
        if self.rate > 0:
            self._budget = min(self._budget + self.rate * (now - self._last_tick), max(self.rate, self.per_message))
        self._last_tick = now
        if self.target and self.sim_valid >= self.target:
            self.done = True
            self.get_logger().info(f"target reached: {self.sim_valid} valid transitions "
                                   f"from {self.sent_commands} commands")
            self.publish_diagnostics()  # final counters; exit a moment later so they are delivered
            self._finish_at = time.monotonic() + 0.5
            return
        while self.flow.can_send():
            n = max(self.per_message, 1)
            if self.target:
                needed = self.flow.needed(self.target)  # if every pair in flight turns out valid
                if needed <= 0:
                    return
                n = min(n, needed)
            if self.rate > 0:
                if self._budget < n:
                    return
                self._budget -= n
            if self.robot is not None:
                self._send_robot(self.sampler.sample(1)[0])
            elif self.per_message <= 1:
                motor = self.sampler.sample(1)[0]
                self.pub_single.publish(codecs.encode_motor_state(motor, self.desc.joint_names, self.now_ns()))
            else:
                self.pub_batch.publish(codecs.encode_motor_batch(self.sampler.sample_float32(n)))
            self.flow.sent(n, now)


    def _tick_dry_run(self) -> None:
        """Print commands at ``rate`` (2 per second by default), 2 x ``transitions`` of them (20 if unbounded)."""
        now = time.monotonic()
        self._budget = min(self._budget + self.rate * (now - self._last_tick), 1.0)
        self._last_tick = now
        total = 2 * self.target if self.target else 20
        if self.sent_commands >= total:
            self.get_logger().info(f"dry run done: {self.sent_commands} commands printed, none sent")
            self.done = True
            self._finish_at = now
            return
        if self._budget >= 1.0:
            self._budget -= 1.0
            self._send_robot(self.sampler.sample(1)[0])
            self.flow.sent(1, now)


def main() -> None:
    raise SystemExit(run(ExplorerNode))


if __name__ == "__main__":
    main()
