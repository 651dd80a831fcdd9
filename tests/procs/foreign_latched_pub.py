"""A foreign node that joins a running graph: undecodable bytes on the latched input topics
in a burst (the writer keeps only the last sample, so the readers see a gap in its sequence numbers), then one conflicting,
well-formed world description. The run's own data stay complete."""
import sys

import numpy as np
import rclpy
from std_msgs.msg import Float32MultiArray, String

from sm_msgs_py import codecs, topics
from proc_node import serve_until_signal

LATCHED = [(topics.WORLD_DESCRIPTION, String), (topics.PROBE_MOTOR, Float32MultiArray),
           (topics.PROBE_POSITION, Float32MultiArray)]


def main() -> None:
    n_garbage = int(sys.argv[1])
    rclpy.init()
    node = rclpy.create_node("foreign_node")
    pubs = {t.name: node.create_publisher(cls, t.name, t.qos) for t, cls in LATCHED}
    world = pubs[topics.WORLD_DESCRIPTION.name]
    print("waiting for the run's graph", flush=True)
    # the run is exploring (the explorer exists) and the recorder, learner and explorer all read us
    while not ("sm_explorer" in node.get_node_names() and world.get_subscription_count() >= 3
               and all(p.get_subscription_count() >= 1 for p in pubs.values())):
        rclpy.spin_once(node, timeout_sec=0.05)
    rng = np.random.default_rng(5)
    for i in range(n_garbage):
        for pub in pubs.values():
            body = rng.integers(0, 256, int(rng.integers(0, 300)), dtype=np.uint8).tobytes()
            pub.publish((b"\x00\x01\x00\x00" + body) if i % 2 else body)  # half with a CDR header
    wrong = codecs.WorldDescription(world="discrete", joint_names=("x1", "x2", "x3"), motor_low=(0.0,) * 3,
                                    motor_high=(1.0,) * 3, sensation_kind="abstract", sensation_size=4)
    world.publish(codecs.encode_world_description(wrong))
    print(f"published {n_garbage} undecodable payloads per latched topic, then one conflicting world", flush=True)
    serve_until_signal(node)


if __name__ == "__main__":
    main()
