"""The recorder as a real OS process: raw bytes as published, latched topic from a publisher that
started first, runtime-typed /sm/sensation, and an indexed bag after SIGINT or SIGTERM."""
import signal
import sys

import pytest
from mcap.reader import make_reader

from diagnostic_msgs.msg import DiagnosticArray

from sm_msgs_py import bag, cdr, topics
from proc_util import REPO, reap, start, wait_for
from test_graph import ros_node, spin_until  # noqa: F401 - the fixture

sys.path.insert(0, str(REPO / "tests" / "procs"))
from bag_messages import latched_message, stream_messages  # noqa: E402

COUNT, SEED = 25, 4


def _log_has(path, text):
    return path.exists() and text in path.read_text(errors="replace")


@pytest.mark.integration
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_recorder_writes_indexed_bag_of_raw_bytes(tmp_path, sig, ros_node):
    diags: dict[str, float] = {}

    def on_diag(msg):
        for st in msg.status:
            if st.name == "sm_recorder":
                diags.update({kv.key: float(kv.value) for kv in st.values})

    ros_node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS.name, on_diag, topics.DIAGNOSTICS.qos)
    out = tmp_path / "rec" / "run.mcap"
    env = {"PYTHONPATH": str(REPO / "tests" / "procs")}
    pub_log, rec_log = tmp_path / "pub.log", tmp_path / "rec.log"
    pub = start(["tests/procs/bag_pub.py", str(COUNT), str(SEED)], pub_log, env)
    procs = [pub]
    try:
        assert wait_for(lambda: _log_has(pub_log, "latched"), 30), pub_log.read_text()
        rec = start(["-m", "sm_msgs_py.nodes.recorder", "--ros-args", "-p", f"output:={out}"], rec_log)
        procs.insert(0, rec)
        assert wait_for(lambda: _log_has(pub_log, "done"), 45), pub_log.read_text() + rec_log.read_text()
        assert wait_for(lambda: _log_has(rec_log, "recording /sm/sensation"), 30), rec_log.read_text()
        # every message delivered: the recorder's own counters say so (a busy machine delays them)
        want = {"written/sm/transitions": COUNT, "written/sm/joint_states": COUNT, "written/sm/sensation": COUNT}
        assert spin_until(ros_node, lambda: all(diags.get(k, 0) >= n for k, n in want.items()), 120), diags
        rec.send_signal(sig)
        rc = rec.wait(timeout=20)
    finally:
        reap(procs)
    log = rec_log.read_text()
    assert rc == 0, log
    assert str(out) in log
    with open(out, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None and summary.chunk_indexes
    counts = {ch.topic: summary.statistics.channel_message_counts.get(cid, 0) for cid, ch in summary.channels.items()}
    types = {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()}
    assert counts["/sm/world_description"] == 1
    for name in ("/sm/joint_states", "/sm/transitions", "/sm/sensation"):
        assert counts[name] == COUNT, (name, counts, log)
    assert types["/sm/sensation"] == "sensor_msgs/msg/LaserScan"
    assert types["/sm/joint_states"] == "sensor_msgs/msg/JointState"
    sensation_qos = next(ch for ch in summary.channels.values() if ch.topic == "/sm/sensation").metadata
    assert "reliability: reliable" in sensation_qos["offered_qos_profiles"]
    # Payloads are the bytes DDS delivered, identical to our canonical CDR, in publish order.
    expected = {name: [cdr.serialize(m) for m in msgs] for name, msgs in stream_messages(COUNT, SEED).items()}
    expected["/sm/world_description"] = [cdr.serialize(latched_message())]
    got: dict = {}
    for topic, _, _, data in bag.read_messages(out, topics=list(expected), decode=False):
        got.setdefault(topic, []).append(bytes(data))
    assert got == expected
    s = bag.bag_summary(out)
    assert s["indexed"] and s["profile"] == "ros2" and "/diagnostics" in s["topics"]
