"""Publish malformed messages on every topic a node subscribes to, then good motor commands.

Usage: garbage_pub.py GOOD_PAIRS [READERS_JSON]. READERS_JSON maps a topic to the subscriptions
its publisher must have matched before anything is sent (default 1 each): a count of one could be
the test's own reader, and a node matched later would miss its (volatile) garbage."""
import array
import json
import math
import sys
import time

import numpy as np
import rclpy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float32MultiArray

from sm_msgs_py import codecs, topics
from proc_node import serve_until_signal


def garbage():
    """(topic, message) pairs, each breaking the contract a different way."""
    names = ["m1", "m2", "m3"]
    bad_layout = codecs.encode_motor_batch(np.zeros((4, 3), np.float32))
    bad_layout.layout.dim[0].label = "commands"
    short = codecs.encode_motor_batch(np.zeros((4, 3), np.float32))
    short.data = array.array("f", list(short.data)[:-2])
    nan_batch = codecs.encode_motor_batch(np.zeros((4, 3), np.float32))
    nan_batch.data[4] = float("nan")
    wide = codecs.encode_motor_batch(np.zeros((2, 4), np.float32))
    bad_tr = codecs.encode_transitions(np.zeros((2, 3)), np.zeros((2, 4)), np.zeros((2, 3)), np.zeros((2, 4)))
    bad_tr.layout.dim[2].label = "s"
    nan_tr = codecs.encode_transitions(np.zeros((2, 3)), np.zeros((2, 4)), np.zeros((2, 3)), np.zeros((2, 4)))
    nan_tr.data[1] = float("inf")
    wrong_sizes = codecs.encode_transitions(np.zeros((2, 2)), np.zeros((2, 4)), np.zeros((2, 2)), np.zeros((2, 4)))
    return [
        (topics.MOTOR_COMMAND.name, JointState(name=["a", "b", "c"], position=[0.0, 1.0, 4.0])),
        (topics.MOTOR_COMMAND.name, JointState(name=names, position=[0.0, 1.0])),
        (topics.MOTOR_COMMAND.name, JointState(name=names, position=[0.0, math.nan, 4.0])),
        (topics.MOTOR_COMMAND.name, JointState(name=names, position=[0.0, 99.0, 4.0])),
        (topics.MOTOR_COMMAND.name, JointState()),
        (topics.MOTOR_COMMAND_BATCH.name, bad_layout),
        (topics.MOTOR_COMMAND_BATCH.name, short),
        (topics.MOTOR_COMMAND_BATCH.name, nan_batch),
        (topics.MOTOR_COMMAND_BATCH.name, wide),
        (topics.MOTOR_COMMAND_BATCH.name, codecs.encode_motor_batch(np.full((2, 3), 50.0, np.float32))),
        (topics.TRANSITIONS.name, bad_tr),
        (topics.TRANSITIONS.name, nan_tr),
        (topics.TRANSITIONS.name, wrong_sizes),
        (topics.TRANSITIONS.name, Float32MultiArray(layout=codecs.encode_matrix(np.zeros((1, 1)), "x", "y").layout)),
        (topics.ENCODING.name, codecs.encode_matrix(np.zeros((3, 3)), "probe", "motor")),
        (topics.LEARNER_STATUS.name, codecs.encode_metrics({"stepz": 1}, "sm_learner")),
    ]


CONTRACT_QOS = {t.name: t.qos for t in topics.ALL_TOPICS}  # what the real publisher offers (latched or not)


def main() -> None:
    good_pairs = int(sys.argv[1])
    rclpy.init()
    node = rclpy.create_node("test_garbage_pub")
    msgs = garbage()
    pubs = {}
    for topic, msg in msgs:
        if (topic, type(msg)) not in pubs:
            pubs[(topic, type(msg))] = node.create_publisher(type(msg), topic, CONTRACT_QOS[topic])
    readers = json.loads(sys.argv[2]) if len(sys.argv) > 2 else {}
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and any(p.get_subscription_count() < readers.get(t, 1)
                                              for (t, _), p in pubs.items()):
        rclpy.spin_once(node, timeout_sec=0.05)
    print("matched", {t: p.get_subscription_count() for (t, _), p in pubs.items()}, flush=True)
    time.sleep(0.5)
    for topic, msg in msgs:
        pubs[(topic, type(msg))].publish(msg)
    # Then good traffic: lattice commands of the discrete world, one JointState at a time.
    good = pubs[(topics.MOTOR_COMMAND.name, JointState)]
    rng = np.random.default_rng(0)
    values = np.array([0.0, 1.0, 4.0, 9.0, 16.0])
    for _ in range(2 * good_pairs):
        m = [values[rng.integers(5)], values[rng.integers(5)], float(rng.integers(5))]
        good.publish(codecs.encode_motor_state(m, ["m1", "m2", "m3"]))
        time.sleep(0.001)
    print("sent", len(msgs), "garbage and", good_pairs, "good pairs", flush=True)
    serve_until_signal(node)


if __name__ == "__main__":
    main()
