"""Receive every contract message as raw CDR bytes, save them to an .npz, exit."""
import sys
import time

import numpy as np
import rclpy

from sm_msgs_py import topics
from contract_messages import messages


def main() -> None:
    out = sys.argv[1]
    rclpy.init()
    node = rclpy.create_node("test_contract_sub")
    received: dict[str, bytes] = {}
    expected = messages(int(sys.argv[2]))
    for topic, msg in expected:
        node.create_subscription(type(msg), topic, lambda raw, t=topic: received.__setitem__(t, raw),
                                 topics.LATCHED_QOS, raw=True)
    deadline = time.monotonic() + 60
    while len(received) < len(expected) and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    np.savez(out, **{t.strip("/").replace("/", "__"): np.frombuffer(r, dtype=np.uint8) for t, r in received.items()})
    node.destroy_node()
    rclpy.try_shutdown()
    sys.exit(0 if len(received) == len(expected) else 3)


if __name__ == "__main__":
    main()
