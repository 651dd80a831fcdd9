"""Topic names, message types and QoS profiles of the project: the graph's one contract."""
from __future__ import annotations

from dataclasses import dataclass

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

# Reliable, deep queue: commands and transitions must not be lost while a subscriber is busy.
STREAM_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
# Published once and latched: late joiners (a learner started later, the recorder) still get it.
LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
# Metrics and status: reliable, modest depth.
STATUS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)


@dataclass(frozen=True)
class Topic:
    name: str
    type: str  # ROS type name, package/msg/Type
    qos: QoSProfile
    publisher: str
    subscribers: str
    what: str
    ground_truth: bool = False


WORLD_DESCRIPTION = Topic("/sm/world_description", "std_msgs/msg/String", LATCHED_QOS, "simulator",
                          "explorer, learner, recorder", "JSON: joint names, motor ranges, sensation kind and size")
PROBE_MOTOR = Topic("/sm/probe/motor", "std_msgs/msg/Float32MultiArray", LATCHED_QOS, "simulator",
                    "learner, recorder", "probe motor grid, N x n_m (probe, motor)")
PROBE_POSITION = Topic("/sm/probe/position", "std_msgs/msg/Float32MultiArray", LATCHED_QOS, "simulator",
                       "evaluator, recorder", "ground-truth sensor positions of the probe grid, N x 2 (probe, position)",
                       ground_truth=True)
MOTOR_COMMAND = Topic("/sm/motor_command", "sensor_msgs/msg/JointState", STREAM_QOS, "explorer",
                      "simulator", "one motor command (joint positions)")
MOTOR_COMMAND_BATCH = Topic("/sm/motor_command_batch", "std_msgs/msg/Float32MultiArray", STREAM_QOS, "explorer",
                            "simulator", "K motor commands in one message, K x n_m (command, motor)")
JOINT_STATES = Topic("/sm/joint_states", "sensor_msgs/msg/JointState", STREAM_QOS, "simulator",
                     "recorder", "the applied motor state, stamped like its sensation")
SENSATION = Topic("/sm/sensation", "(world-dependent)", STREAM_QOS, "simulator", "recorder",
                  "LaserScan (arm), Image 1 x 16 32FC3 (arm_rgb), Float32MultiArray (discrete)")
TRANSITIONS = Topic("/sm/transitions", "std_msgs/msg/Float32MultiArray", STREAM_QOS, "simulator",
                    "learner, recorder", "batch of paired transitions (transition; m_t, s_t, m_t1, s_t1)")
TRANSLATION = Topic("/sm/ground_truth/translation", "std_msgs/msg/Float32MultiArray", STREAM_QOS, "simulator",
                    "recorder", "environment translation of each transition row (transition; translation_t, translation_t1)",
                    ground_truth=True)
ENCODING = Topic("/sm/encoding", "std_msgs/msg/Float32MultiArray", STREAM_QOS, "learner", "evaluator, recorder",
                 "encoding h of the probe motor grid, N x dim_H (probe, encoding)")
LEARNER_STATUS = Topic("/sm/learner/status", "diagnostic_msgs/msg/DiagnosticArray", STATUS_QOS, "learner",
                       "evaluator, launcher, recorder", "step, loss, learning rate, buffer size, counters")
SIMULATOR_STATUS = Topic("/sm/simulator/status", "diagnostic_msgs/msg/DiagnosticArray", STATUS_QOS, "simulator",
                         "explorer (flow control), recorder", "messages and commands processed, valid/discarded pairs")
METRICS = Topic("/sm/metrics", "diagnostic_msgs/msg/DiagnosticArray", STATUS_QOS, "evaluator",
                "launcher, recorder", "step, loss, Q_p, Q_h")
DIAGNOSTICS = Topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", STATUS_QOS, "every node",
                    "launcher, recorder", "per-node counters: received, rejected, published, discarded")

ALL_TOPICS: tuple[Topic, ...] = (
    WORLD_DESCRIPTION, PROBE_MOTOR, PROBE_POSITION, MOTOR_COMMAND, MOTOR_COMMAND_BATCH, JOINT_STATES,
    SENSATION, TRANSITIONS, TRANSLATION, ENCODING, LEARNER_STATUS, SIMULATOR_STATUS, METRICS, DIAGNOSTICS,
)
GROUND_TRUTH_TOPICS = frozenset(t.name for t in ALL_TOPICS if t.ground_truth)

SENSATION_TYPES = {
    "distance": "sensor_msgs/msg/LaserScan",
    "rgb": "sensor_msgs/msg/Image",
    "abstract": "std_msgs/msg/Float32MultiArray",
}


def sensation_type(kind: str) -> str:
    """ROS type carrying a sensation of the given kind."""
    try:
        return SENSATION_TYPES[kind]
    except KeyError:
        raise ValueError(f"sensation_kind={kind!r}: must be one of {', '.join(SENSATION_TYPES)}") from None


def markdown_table() -> str:
    """The topic table of the README, generated from this module so the two never drift."""
    rows = ["| topic | type | QoS | publisher | subscribers | content |", "|---|---|---|---|---|---|"]
    for t in ALL_TOPICS:
        durability = "transient local" if t.qos.durability == DurabilityPolicy.TRANSIENT_LOCAL else "volatile"
        qos = f"reliable, {durability}, depth {t.qos.depth}"
        rows.append(f"| `{t.name}` | `{t.type}` | {qos} | {t.publisher} | {t.subscribers} | {t.what} |")
    return "\n".join(rows)
