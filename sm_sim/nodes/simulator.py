"""Simulator node: answers motor commands with sensations; pairs them into transitions.

A thin shell around :class:`sm_sim.Exploration` (the one-sample ``step`` path). Publishes,
once and latched, the world description and the probe grid (motor states on one topic,
ground-truth positions on another); per command the joint state and the sensation stamped
with the same time; per ``transitions_per_message`` valid transitions one transition batch
and the aligned ground-truth translations. Discarded pairs are counted, never published.

Commands arrive one by one (``/sm/motor_command``, JointState, what a real arm driver
speaks) or K at a time (``/sm/motor_command_batch``), the fast path for simulation; in the
batched path only the last command of each batch is echoed on the live joint-state and
sensation topics (the transitions topic stays the complete record).

With ``publish_visualization`` (default on) the world is also drawn on ``/sm/visualization/world``
(MarkerArray in frame ``sm_world``, built by :mod:`sm_sim.scene`): at most every ``markers_period``
seconds while the scene moves, stamped like the joint state it shows, and again after
``markers_keepalive`` seconds when nothing moved. The picture is built on the timer, never per
command, so its cost does not grow with the command rate.
"""
from __future__ import annotations

import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from std_msgs.msg import Float32MultiArray, String
from visualization_msgs.msg import MarkerArray

from sm_msgs_py import codecs, graph, topics
from sm_msgs_py.errors import ContractError
from sm_msgs_py.node import SmNode, run

from sm_sim import WORLDS, Exploration, SimConfigError, make_world
from sm_sim.scene import scene

_SENSATION_MSG = {"distance": "LaserScan", "rgb": "Image", "abstract": "Float32MultiArray"}


def motor_values(world) -> list[list[float]] | None:
    """The discrete motor lattice of a world whose motor space is a lattice, else None."""
    lattice = getattr(world, "motor_values", None)
    if callable(lattice):
        return lattice()
    if world.name == "discrete":
        probe, _ = world.probe_grid()
        return [sorted(set(probe[:, j].tolist())) for j in range(probe.shape[1])]
    return None


def world_description(world, exploration: str) -> codecs.WorldDescription:
    """What the agent may know: joints, motor ranges (and lattice), sensation kind and size.

    The world's other parameters (segment lengths, objects, ray angles, translation
    amplitude) would give away the kinematics p(m) and the room; they stay out of this
    latched topic, which the learner subscribes to, and go to the simulator's log instead.
    """
    d = world.describe()
    params = {}
    values = motor_values(world)
    if values is not None:
        params["motor_values"] = values
    return codecs.WorldDescription(world=d["world"], joint_names=tuple(d["joint_names"]),
                                   motor_low=tuple(d["motor_low"]), motor_high=tuple(d["motor_high"]),
                                   sensation_kind=d["sensation_kind"], sensation_size=int(d["sensation_size"]),
                                   seed=int(d["seed"]), exploration=exploration, parameters=params)


class SimulatorNode(SmNode):
    def __init__(self) -> None:
        super().__init__(graph.ros_name("simulator"))
        world_name = self.param("world", "discrete", "world: " + " | ".join(WORLDS), choices=WORLDS)
        seed = self.param("seed", 0, "seed of the world, the motor-independent translations and everything else",
                          low=0)
        regime = self.param("exploration", "MMT", "exploration regime: MTM | MM | MMT", choices=("MTM", "MM", "MMT"))
        block = self.param("block_size", 100, "MMT: attempted transitions between two translations", low=1)
        self.per_message = self.param("transitions_per_message", 100,
                                      "valid transitions gathered into one /sm/transitions message", low=1,
                                      high=1_000_000)
        flush = self.param("flush_period", 0.2, "seconds after which a partial transition batch is published",
                           low=0.001, high=3600.0)
        self.echo_samples = self.param("publish_samples", True,
                                       "publish joint state and sensation for each command (last of a batch)")
        self.visualize = bool(self.param("publish_visualization", True,
                                         "publish the world as a MarkerArray (room, arm, rays, translation)"))
        self.markers_period = float(self.param("markers_period", 1.0,
                                               "seconds between two world pictures while the scene moves", low=0.05))
        self.markers_keepalive = float(self.param("markers_keepalive", 30.0,
                                                  "seconds after which an unchanged world picture is sent again",
                                                  low=0.05))
        amplitude = float(self.param("translation_amplitude", 0.0, "arm worlds: the largest translation along each "
                                     "axis (uniform over [-A, A]^2; 0: the world's default, its size: the paper's "
                                     "reading, docs/sim.md; 6 is the project's earlier default)", low=0.0))
        try:
            world_params = {"translation_amplitude": amplitude} if amplitude > 0 and world_name != "discrete" else {}
            self.world = make_world(world_name, int(seed), **world_params)
            self.exploration = Exploration(self.world, regime, int(seed), block_size=int(block))
        except SimConfigError as exc:
            self.get_logger().fatal(str(exc))
            raise
        self.kind = self.world.sensation_kind
        self.joint_names = list(self.world.joint_names)
        self.low, self.high = self.world.motor_low, self.world.motor_high

        self.description = world_description(self.world, regime)
        latched = topics.LATCHED_QOS
        self.pub_world = self.create_publisher(String, topics.WORLD_DESCRIPTION.name, latched)
        self.pub_probe_m = self.create_publisher(Float32MultiArray, topics.PROBE_MOTOR.name, latched)
        self.pub_probe_p = self.create_publisher(Float32MultiArray, topics.PROBE_POSITION.name, latched)
        stream = topics.STREAM_QOS
        self.pub_joints = self.create_publisher(JointState, topics.JOINT_STATES.name, stream)
        msg_type = type(codecs.encode_sensation(np.ones(3 if self.kind == "rgb" else 1, np.float32), self.kind))
        self.pub_sensation = self.create_publisher(msg_type, topics.SENSATION.name, stream)
        self.pub_transitions = self.create_publisher(Float32MultiArray, topics.TRANSITIONS.name, stream)
        self.pub_translation = self.create_publisher(Float32MultiArray, topics.TRANSLATION.name, stream)
        self.pub_status = self.create_publisher(DiagnosticArray, topics.SIMULATOR_STATUS.name, topics.SIMULATOR_STATUS.qos)

        probe_m, probe_p = self.world.probe_grid()
        self.pub_world.publish(codecs.encode_world_description(self.description))
        self.pub_probe_m.publish(codecs.encode_matrix(probe_m, "probe", "motor"))
        self.pub_probe_p.publish(codecs.encode_matrix(probe_p, "probe", "position"))

        self.commands = 0
        self.messages = 0
        self.published = 0
        self._status_at = 0.0
        self._rows: list = []
        self.create_subscription(JointState, topics.MOTOR_COMMAND.name,
                                 self.guarded(topics.MOTOR_COMMAND.name, self.on_command), stream)
        self.create_subscription(Float32MultiArray, topics.MOTOR_COMMAND_BATCH.name,
                                 self.guarded(topics.MOTOR_COMMAND_BATCH.name, self.on_command_batch), stream)
        self.create_timer(float(flush), self.flush)
        self.create_timer(0.1, lambda: self._publish_status(0.0))
        self._setup_markers()
        self.get_logger().info(
            f"world={world_name} seed={seed} exploration={regime} sensation={self.kind}[{self.world.sensation_size}] "
            f"probe grid {probe_m.shape[0]} states; world parameters (not published): {self.world.describe()}")

    # ------------------------------------------------------------------ input
    def _check_range(self, motors: np.ndarray, field: str) -> None:
        bad = (motors < self.low) | (motors > self.high)
        if bad.any():
            r, c = map(int, np.argwhere(bad)[0])
            raise ContractError(f"{field}[{self.joint_names[c]}]", float(motors[r, c]),
                                f"outside the motor range [{self.low[c]}, {self.high[c]}]")

    def on_command(self, msg: JointState) -> None:
        self.messages += 1
        try:
            m = codecs.decode_motor_state(msg, self.joint_names, self.low, self.high)
            self._apply(m[None, :])
        finally:
            self._publish_status()

    def on_command_batch(self, msg: Float32MultiArray) -> None:
        self.messages += 1
        try:
            motors = codecs.decode_motor_batch(msg, len(self.joint_names)).astype(np.float64)
            self._check_range(motors, "data")
            self._apply(motors)
        finally:
            self._publish_status()

    def _apply(self, motors: np.ndarray) -> None:
        try:
            results = self.exploration.step_many(motors)
        except SimConfigError as exc:  # the decoders already check; keep the core's word too
            raise ContractError("position", motors.tolist(), exc.reason) from None
        self.commands += len(results)
        self._rows.extend(r.transition for r in results if r.transition is not None)
        stamp = self.now_ns()
        if self.echo_samples and results:
            self._echo(motors[-1], results[-1], stamp)
        if results:
            self._scene_state = (motors[-1].copy(), results[-1].translation, results[-1].sensation, stamp)
        if len(self._rows) >= self.per_message:
            self.flush()

    def _echo(self, m: np.ndarray, res, stamp: int) -> None:
        self.pub_joints.publish(codecs.encode_motor_state(m, self.joint_names, stamp))
        if res.sensation is not None:
            self.pub_sensation.publish(codecs.encode_sensation(res.sensation, self.kind, stamp))

    # ------------------------------------------------------------------ visualization
    def _setup_markers(self) -> None:
        """The world picture: on a timer, only when the scene moved (or after the keep-alive), so its
        rate stays bounded however fast commands come. Stamped like the joint state it shows."""
        self._scene_state = None
        self._scene_sent: tuple | None = None
        self._scene_sent_at = -np.inf
        if not self.visualize:
            return
        self.pub_markers = self.create_publisher(MarkerArray, topics.WORLD_MARKERS.name, topics.WORLD_MARKERS.qos)
        m0 = np.clip(np.zeros(len(self.joint_names)), self.low, self.high)
        t0 = self.exploration.translation.copy()
        sensed, valid = self.world.sense(m0, t0)
        self._scene_state = (m0, t0, sensed[0] if valid[0] else None, self.now_ns())
        self.publish_markers()
        self.create_timer(self.markers_period, self.publish_markers)

    def publish_markers(self) -> None:
        state = self._scene_state
        if state is None:
            return
        now = time.monotonic()
        if state is self._scene_sent and now - self._scene_sent_at < self.markers_keepalive:
            return
        motor, translation, sensation, stamp = state
        specs = scene(self.world, motor, translation, sensation)
        self.pub_markers.publish(codecs.encode_markers(specs, topics.WORLD_FRAME, stamp))
        self._scene_sent, self._scene_sent_at = state, now

    # ------------------------------------------------------------------ output
    def flush(self) -> None:
        while self._rows:
            chunk, self._rows = self._rows[: self.per_message], self._rows[self.per_message:]
            stack = lambda name: np.stack([getattr(t, name) for t in chunk])  # noqa: E731
            self.pub_transitions.publish(codecs.encode_transitions(stack("m_t"), stack("s_t"),
                                                                   stack("m_t1"), stack("s_t1")))
            self.pub_translation.publish(codecs.encode_translations(stack("translation_t"),
                                                                    stack("translation_t1")))
            self.published += len(chunk)

    def close(self) -> None:
        self.flush()  # a partial batch of valid transitions is published, not lost, at shutdown
        self._publish_status(0.0)  # and the final counters the explorer and the launcher compare

    def waiting_for(self) -> str:
        return "motor commands" if self.messages == 0 else ""

    def counters(self) -> dict[str, float]:
        c = self.exploration.counters
        return {"messages": self.messages, "commands": self.commands, "attempted": c["attempted"], "valid": c["valid"],
                "discarded": c["discarded"], "published": self.published,
                "command_gaps": sum(self.sequences.gaps.values())}

    def _publish_status(self, period: float = 0.02) -> None:
        """Progress for the explorer's flow control (messages processed), at most every ``period`` s."""
        now = time.monotonic()
        if now - self._status_at < period:
            return
        self._status_at = now
        self.pub_status.publish(codecs.encode_metrics({"rejected": self.rejections.total, **self.counters()},
                                                      self.get_name()))


def main() -> None:
    raise SystemExit(run(SimulatorNode))


if __name__ == "__main__":
    main()
