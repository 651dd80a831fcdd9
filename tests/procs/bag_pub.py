"""Publisher for the recorder test: a latched world description at once, then (once every stream
topic has a subscriber) COUNT messages on /sm/joint_states, /sm/transitions and /sm/sensation
(LaserScan); prints 'latched' and 'done', then spins until SIGINT."""
import sys
import time

import rclpy

from sm_msgs_py import topics
from bag_messages import latched_message, stream_messages
from proc_node import serve_until_signal, wait_matched


def main() -> None:
    count, seed = int(sys.argv[1]), int(sys.argv[2])
    rclpy.init()
    node = rclpy.create_node("test_bag_pub")
    latched = node.create_publisher(type(latched_message()), topics.WORLD_DESCRIPTION.name, topics.LATCHED_QOS)
    streams = stream_messages(count, seed)
    pubs = {name: node.create_publisher(type(msgs[0]), name, topics.STREAM_QOS) for name, msgs in streams.items()}
    latched.publish(latched_message())
    print("latched", flush=True)
    wait_matched(node, pubs.values())
    time.sleep(0.5)  # let the subscriptions' side of the match settle
    for k in range(count):
        for name, msgs in streams.items():
            pubs[name].publish(msgs[k])
        time.sleep(0.002)
    print("done", flush=True)
    serve_until_signal(node)


if __name__ == "__main__":
    main()
