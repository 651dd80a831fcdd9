"""Publish every contract message once, on its own topic, then spin until SIGINT."""
import sys

import rclpy

from sm_msgs_py import topics
from contract_messages import messages
from proc_node import serve_until_signal, wait_matched


def main() -> None:
    rclpy.init()
    node = rclpy.create_node("test_contract_pub")
    pubs = [(node.create_publisher(type(m), t, topics.LATCHED_QOS), m) for t, m in messages(int(sys.argv[1]))]
    wait_matched(node, [p for p, _ in pubs])
    for p, m in pubs:
        p.publish(m)
    print("published", len(pubs), flush=True)
    serve_until_signal(node)


if __name__ == "__main__":
    main()
