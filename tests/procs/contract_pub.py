"""Publish every contract message once, on its own topic, then spin until SIGINT."""
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException

from sm_msgs_py import topics
from contract_messages import messages


def main() -> None:
    rclpy.init()
    node = rclpy.create_node("test_contract_pub")
    pubs = [(node.create_publisher(type(m), t, topics.LATCHED_QOS), m) for t, m in messages(int(sys.argv[1]))]
    try:
        deadline = time.monotonic() + 60
        while any(p.get_subscription_count() == 0 for p, _ in pubs) and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        for p, m in pubs:
            p.publish(m)
        print("published", len(pubs), flush=True)
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
