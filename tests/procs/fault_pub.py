"""A foreign node on the run's domain: conflicting latched inputs, impossible status counters, a
degenerate encoding, then random CDR bytes on every topic the graph's nodes subscribe to."""
import json
import sys
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import JointState
from std_msgs.msg import Float32MultiArray, String

from sm_msgs_py import codecs, topics
from proc_node import serve_until_signal, wait_matched

SUBSCRIBED = [(topics.WORLD_DESCRIPTION, String), (topics.PROBE_MOTOR, Float32MultiArray),
              (topics.PROBE_POSITION, Float32MultiArray), (topics.MOTOR_COMMAND, JointState),
              (topics.MOTOR_COMMAND_BATCH, Float32MultiArray), (topics.TRANSITIONS, Float32MultiArray),
              (topics.ENCODING, Float32MultiArray), (topics.LEARNER_STATUS, DiagnosticArray),
              (topics.SIMULATOR_STATUS, DiagnosticArray)]


def status(values: dict) -> DiagnosticArray:
    s = DiagnosticStatus(name="sm_simulator", values=[KeyValue(key=k, value=v) for k, v in values.items()])
    return DiagnosticArray(status=[s])


def faults_once(pubs: dict, rng: np.random.Generator) -> None:
    """Conflicting once-published inputs, impossible status counters and a degenerate encoding."""
    wrong_world = codecs.WorldDescription(world="discrete", joint_names=("x1", "x2", "x3"), motor_low=(0.0,) * 3,
                                          motor_high=(1.0,) * 3, sensation_kind="abstract", sensation_size=4)
    pubs[topics.WORLD_DESCRIPTION.name].publish(codecs.encode_world_description(wrong_world))
    pubs[topics.PROBE_MOTOR.name].publish(codecs.encode_matrix(np.full((125, 3), 1.0), "probe", "motor"))
    pubs[topics.PROBE_POSITION.name].publish(codecs.encode_matrix(rng.uniform(0, 1, (125, 2)), "probe", "position"))
    # impossible counters in the simulator's status (the explorer's flow control reads them)
    pubs[topics.SIMULATOR_STATUS.name].publish(status({"messages": "nan", "commands": "1", "attempted": "0", "valid": "0"}))
    pubs[topics.SIMULATOR_STATUS.name].publish(status({"messages": "1e999", "commands": "1", "attempted": "0", "valid": "0"}))
    # a degenerate encoding: every probe encoded alike
    pubs[topics.ENCODING.name].publish(codecs.encode_matrix(np.zeros((125, 3)), "probe", "encoding"))


def main() -> None:
    n_random = int(sys.argv[1])
    rclpy.init()
    node = rclpy.create_node("foreign_node")
    pubs = {t.name: node.create_publisher(cls, t.name, t.qos) for t, cls in SUBSCRIBED}
    wait_matched(node, pubs.values(), timeout=60)
    time.sleep(1.0)
    rng = np.random.default_rng(8)
    faults_once(pubs, rng)
    # random bytes on every subscribed topic: half with a valid CDR encapsulation header
    for i in range(n_random):
        for t, _ in SUBSCRIBED:
            body = rng.integers(0, 256, int(rng.integers(0, 300)), dtype=np.uint8).tobytes()
            pubs[t.name].publish((b"\x00\x01\x00\x00" + body) if i % 2 else body)
        time.sleep(0.002)
    print(f"published the faults and {n_random} random payloads per topic", flush=True)
    # A subscriber that matched late (discovery is slow on a busy machine, and one subscriber
    # matched is not all of them) has missed the volatile faults: repeat them until stopped.
    node.create_timer(1.0, lambda: faults_once(pubs, rng))
    serve_until_signal(node)


if __name__ == "__main__":
    main()
