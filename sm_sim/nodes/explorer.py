"""Explorer node: random motor commands, uniform over the ranges the world description gives.

It reads the motor space from the latched world description (joint names, ranges and, for a
lattice motor space such as the discrete world's, the lattice values) and keeps no copy of
it in its own configuration. Flow control: it never has more than ``window`` command
messages in flight, counting what the simulator reports as processed, so a reliable
subscriber's queue never overflows and no command is lost. It stops once the simulator
reports ``transitions`` valid transitions (0: never) and then exits if asked.

Robot mode (when the world description comes from the robot bridge, ``sm-robot``, and names a
command topic): it babbles uniformly inside the configured joint limits and publishes one
``JointTrajectory`` (one point, ``time_from_start`` set) or ``Float64MultiArray`` per command on
the arm's controller topic, with one command in flight: the next goes out only when the bridge
reports the previous one settled or timed out. ``dry_run`` prints the commands instead of
sending them (nothing reaches the arm).
"""
from __future__ import annotations

import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from std_msgs.msg import Float32MultiArray, String

from sm_msgs_py import codecs, topics
from sm_msgs_py.errors import ContractError
from sm_msgs_py.node import SmNode, run

from sm_sim.nodes import robot_io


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
        self.sent_messages = 0
        self.sent_commands = 0
        self.sim_messages = 0
        self.sim_commands = 0
        self.sim_attempted = 0
        self.sim_valid = 0
        self.sim_seen = False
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

    def on_world(self, msg: String) -> None:
        desc = codecs.decode_world_description(msg)
        if self.desc is None:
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
        v = codecs.decode_metrics(msg, required=("messages", "commands", "attempted", "valid"))
        self.sim_attempted = int(v["attempted"])
        self.sim_messages = int(v["messages"])
        self.sim_commands = int(v["commands"])
        self.sim_valid = int(v["valid"])
        self.sim_seen = True
        if self.robot is not None and not self.dry_run and not self.done:
            self.tick()  # one command in flight: send the next as soon as the bridge reports this one

    def counters(self) -> dict[str, float]:
        return {"sent_messages": self.sent_messages, "sent_commands": self.sent_commands,
                "acknowledged": self.sim_messages, "valid": self.sim_valid}

    def tick(self) -> None:
        if self.done:
            # Exit a moment after the target, once someone listens to the final counters (a
            # short-lived explorer may end before discovery has matched its /diagnostics).
            now = time.monotonic()
            listened = self._diag_pub.get_subscription_count() > 0
            if self.exit_when_done and now >= self._finish_at and (listened or now >= self._finish_at + 3):
                self.publish_diagnostics()
                self._finish_at = float("inf")
                self._exit_at = now + 0.3
            if now >= getattr(self, "_exit_at", float("inf")):
                self.finish(0)
            return
        if self.sampler is None:
            return
        if self.robot is not None and self.dry_run:
            self._tick_dry_run()
            return
        if not self.sim_seen:
            return
        # a status from the simulator does not prove our command publisher has matched yet
        if self.robot is not None:
            if self.pub_robot.get_subscription_count() < self.command_subscribers:
                return
        else:
            publisher = self.pub_batch if self.per_message > 1 else self.pub_single
            if publisher.get_subscription_count() == 0:
                return
        now = time.monotonic()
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
        while self.sent_messages - self.sim_messages < self.window:
            n = max(self.per_message, 1)
            if self.target:
                # commands still needed if every pair in flight turns out valid
                in_flight = self.sent_commands - self.sim_commands
                half_pair = self.sim_commands - 2 * self.sim_attempted  # a first half awaiting its second
                needed = 2 * (self.target - self.sim_valid) - in_flight - half_pair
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
            self.sent_messages += 1
            self.sent_commands += n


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
            self.sent_messages += 1
            self.sent_commands += 1


def main() -> None:
    raise SystemExit(run(ExplorerNode))


if __name__ == "__main__":
    main()
