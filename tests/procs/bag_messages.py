"""Deterministic messages shared by tests/procs/bag_pub.py and tests/test_recorder.py."""
import numpy as np

from sm_msgs_py import codecs


def latched_message():
    return codecs.encode_world_description(dict(
        world="arm", joint_names=["joint1", "joint2"], motor_low=[-1.0, -1.0], motor_high=[1.0, 1.0],
        sensation_kind="distance", sensation_size=8, seed=5))


def stream_messages(count: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    out = {"/sm/joint_states": [], "/sm/transitions": [], "/sm/sensation": []}
    for k in range(count):
        out["/sm/joint_states"].append(codecs.encode_motor_state(rng.uniform(-1, 1, 2), ["joint1", "joint2"], 1000 + k))
        out["/sm/transitions"].append(codecs.encode_transitions(
            *(rng.standard_normal((1 + k % 5, w)).astype(np.float32) for w in (2, 8, 2, 8))))
        out["/sm/sensation"].append(codecs.encode_sensation(rng.uniform(0, 5, 8).astype(np.float32), "distance", 1000 + k))
    return out
