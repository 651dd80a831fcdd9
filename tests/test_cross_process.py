"""Contract messages cross DDS between two OS processes bit for bit, and our own CDR
serialization is byte-identical to what the subscription received."""
import sys

import numpy as np
from rclpy.serialization import deserialize_message

from sm_msgs_py import cdr, codecs
from proc_util import REPO, reap, start

sys.path.insert(0, str(REPO / "tests" / "procs"))
from contract_messages import messages, transition_batches  # noqa: E402

SEED = 11


def _key(topic: str) -> str:
    return topic.strip("/").replace("/", "__")


def test_contract_messages_cross_dds_bit_for_bit(tmp_path):
    out = tmp_path / "received.npz"
    env = {"PYTHONPATH": str(REPO / "tests" / "procs")}
    sub = start(["tests/procs/contract_sub.py", str(out), str(SEED)], tmp_path / "sub.log", env)
    pub = start(["tests/procs/contract_pub.py", str(SEED)], tmp_path / "pub.log", env)
    try:
        rc = sub.wait(timeout=90)
    finally:
        reap([pub, sub])
    assert rc == 0, (tmp_path / "sub.log").read_text() + (tmp_path / "pub.log").read_text()
    got = np.load(out)
    sent = messages(SEED)
    for topic, msg in sent:
        raw = got[_key(topic)].tobytes()
        assert cdr.serialize(msg) == raw, topic
        assert deserialize_message(raw, type(msg)) == msg, topic
    # The transition arrays decode bit for bit.
    for k, arrays in enumerate(transition_batches(SEED, 6)):
        t = codecs.decode_transitions(deserialize_message(got[_key(f"/test/transitions_{k}")].tobytes(),
                                                          type(sent[k][1])))
        for name, arr in zip(codecs.TRANSITION_BLOCKS, arrays):
            assert getattr(t, name).tobytes() == arr.tobytes(), (k, name)
