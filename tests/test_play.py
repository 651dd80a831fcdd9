"""sm-play: a bag's topics back onto the graph, with their recorded QoS, losing nothing at rate 0."""
from __future__ import annotations

import signal
import time

import numpy as np
import pytest
import rclpy
from sensor_msgs.msg import LaserScan
from std_msgs.msg import Float32MultiArray, String
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from sm_msgs_py import codecs, topics
from sm_msgs_py.bag import BagWriter
from sm_msgs_py.play import recorded_qos
from proc_util import reap, start, wait_for

pytestmark = pytest.mark.integration
N = 300


def make_bag(path):
    with BagWriter(path) as w:
        w.add_topic(topics.WORLD_DESCRIPTION.absolute, topics.WORLD_DESCRIPTION.type, topics.LATCHED_QOS)
        w.add_topic(topics.TRANSITIONS.absolute, topics.TRANSITIONS.type, topics.STREAM_QOS)
        w.add_topic("/scan", "sensor_msgs/msg/LaserScan", topics.SENSOR_QOS)
        desc = codecs.WorldDescription("w", ("a",), (-1.0,), (1.0,), "abstract", 1)
        w.write(topics.WORLD_DESCRIPTION.absolute, codecs.encode_world_description(desc), 1_000)
        for i in range(N):
            m = np.full((1, 1), i, np.float32)
            w.write(topics.TRANSITIONS.absolute, codecs.encode_transitions(m, m, m, m), 2_000 + i * 1_000_000)
            if i % 30 == 0:
                w.write("/scan", codecs.encode_sensation(np.ones(3, np.float32), "distance", 1), 2_500 + i * 1_000_000)


def test_recorded_qos_parses_rosbag2_offers():
    text = ("- history: keep_last\n  depth: 5\n  reliability: best_effort\n  durability: volatile\n"
            "- history: 1\n  depth: 50\n  reliability: 1\n  durability: 2\n")
    assert recorded_qos(text) == {"reliable": False, "transient_local": False, "depth": 50, "recorded": True}
    assert recorded_qos("")["reliable"] and not recorded_qos("[]")["recorded"]


def test_play_rate_0_loses_nothing_and_keeps_latched_topics(tmp_path):
    bag = tmp_path / "session.mcap"
    make_bag(bag)
    rclpy.init()
    node = rclpy.create_node("test_play")
    got, world = [], []
    # the contract's reliable queue (depth 1000): the player waits for acknowledgements so that it
    # never has more than half of it in flight, more than the whole bag here
    small = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
    node.create_subscription(Float32MultiArray, topics.TRANSITIONS.absolute,
                             lambda m: got.append(int(codecs.decode_transitions(m).m_t[0, 0])),
                             small)
    node.create_subscription(String, topics.WORLD_DESCRIPTION.absolute,
                             lambda m: world.append(codecs.decode_world_description(m)), topics.LATCHED_QOS)
    scans = []
    node.create_subscription(LaserScan, "/scan", scans.append, topics.RAW_SUBSCRIPTION_QOS)
    p = start(["-m", "sm_msgs_py.play", str(bag), "--rate", "0", "--topics", topics.TRANSITIONS.absolute,
               topics.WORLD_DESCRIPTION.absolute], tmp_path / "play.log")
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and (len(got) < N or p.poll() is None):
            rclpy.spin_once(node, timeout_sec=0.02)
        assert p.wait(timeout=30) == 0, (tmp_path / "play.log").read_text()
    finally:
        reap([p])
        node.destroy_node()
        rclpy.try_shutdown()
    assert got == list(range(N)), (len(got), (tmp_path / "play.log").read_text())
    assert len(world) == 1 and world[0].joint_names == ("a",)
    assert scans == []  # not among --topics
    assert f"{topics.TRANSITIONS.absolute}: {N}" in (tmp_path / "play.log").read_text()


def test_play_loop_until_ctrl_c_and_bad_topic(tmp_path):
    bag = tmp_path / "session.mcap"
    make_bag(bag)
    rclpy.init()
    node = rclpy.create_node("test_play_loop")
    scans = []
    node.create_subscription(LaserScan, "/scan", scans.append, topics.RAW_SUBSCRIPTION_QOS)
    p = start(["-m", "sm_msgs_py.play", str(bag), "--rate", "20", "--loop", "--topics", "/scan"], tmp_path / "loop.log")
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and len(scans) <= 10:  # the bag holds 10 scans: a second loop
            rclpy.spin_once(node, timeout_sec=0.05)
        assert len(scans) > 10, (tmp_path / "loop.log").read_text()
        p.send_signal(signal.SIGINT)
        assert p.wait(timeout=30) == 0
    finally:
        reap([p])
        node.destroy_node()
        rclpy.try_shutdown()
    bad = start(["-m", "sm_msgs_py.play", str(bag), "--topics", "/nope"], tmp_path / "bad.log")
    assert bad.wait(timeout=60) == 2
    assert wait_for(lambda: "'/nope'] not in" in (tmp_path / "bad.log").read_text(), 10)
