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


def _write(path, times, size=16, topic="/blob"):
    """A bag of std_msgs/String messages of ``size`` characters at the given log times (in file order)."""
    with BagWriter(path) as w:
        w.add_topic(topic, "std_msgs/msg/String", topics.STREAM_QOS)
        for i, t in enumerate(times):
            w.write(topic, String(data=f"{i:08d}".ljust(size, "x")), int(t))
    return path


def test_bag_files_merge_in_log_time_order_streamed(tmp_path):
    """A folder's files are merged by log time (not played file after file); a file slightly out of
    order is put back in order; one out by more than the reorder window is played as read and counted."""
    from sm_msgs_py.play import REORDER_NS, bag_messages
    folder = tmp_path / "bag"
    folder.mkdir()
    ms = 1_000_000
    a = _write(folder / "bag_0.mcap", [10 * ms, 30 * ms, 29 * ms, 50 * ms])        # 29 ms: 1 ms out of order
    b = _write(folder / "bag_1.mcap", [20 * ms, 40 * ms, 60 * ms])
    got = [t for t, _, _ in bag_messages([a, b], None)]
    assert got == sorted(got) == [10 * ms, 20 * ms, 29 * ms, 30 * ms, 40 * ms, 50 * ms, 60 * ms]
    late: dict = {}
    c = _write(tmp_path / "late.mcap", [0, REORDER_NS, 3 * REORDER_NS, 10 * ms])   # 10 ms: far too late
    got = [t for t, _, _ in bag_messages([c], None, late)]
    assert got == [0, REORDER_NS, 10 * ms, 3 * REORDER_NS] and late == {c: 1}   # played when read
    only = list(bag_messages([a], {"/nothing"}))
    assert only == []


def test_play_memory_is_bounded_not_the_bags_size(tmp_path):
    """sm-play loaded every message first (a 20 GB camera bag ran out of memory): it now streams.
    Its peak (tracemalloc) playing a bag ten times larger grows by far less than the bag."""
    import tracemalloc
    from sm_msgs_py.play import REORDER_BYTES, play
    size = 100_000
    small = _write(tmp_path / "small.mcap", [i * 10_000_000 for i in range(60)], size)
    big = _write(tmp_path / "big.mcap", [i * 10_000_000 for i in range(600)], size)
    assert big.stat().st_size > 3 * REORDER_BYTES            # much larger than what may be held

    def peak(bag):
        tracemalloc.start()
        try:
            counts = play(str(bag), rate=0, wait=0, quiet=True)
            return counts, tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
    play(str(small), rate=0, wait=0, quiet=True)                 # warm: imports, message classes
    c_small, p_small = peak(small)
    c_big, p_big = peak(big)
    assert c_small == {"/blob": 60} and c_big == {"/blob": 600}
    grown = big.stat().st_size - small.stat().st_size
    assert p_big - p_small < 0.25 * grown, (p_small, p_big, grown)
