"""Deterministic messages of every contract type, shared by the cross-process pub and the test."""
import numpy as np

from sm_msgs_py import codecs


def transition_batches(seed: int, count: int):
    rng = np.random.default_rng(seed)
    for k in range(count):
        n = 1 + k * 7
        yield (rng.standard_normal((n, 3)).astype(np.float32) * 1e3, rng.standard_normal((n, 4)).astype(np.float32),
               rng.standard_normal((n, 3)).astype(np.float32), rng.standard_normal((n, 4)).astype(np.float32) * 1e-30)


def messages(seed: int = 11, count: int = 6):
    """[(topic, message)] covering every message type of the contract, odd sizes included."""
    rng = np.random.default_rng(seed + 1)
    out = [(f"/test/transitions_{k}", codecs.encode_transitions(*b)) for k, b in enumerate(transition_batches(seed, count))]
    out += [
        ("/test/joint_state", codecs.encode_motor_state(rng.uniform(-3, 3, 3), ["joint1", "j2", "j_three"], 123456789)),
        ("/test/laser", codecs.encode_sensation(rng.uniform(0, 9, 10).astype(np.float32), "distance", 5)),
        ("/test/image", codecs.encode_sensation(rng.uniform(0, 1, 48).astype(np.float32), "rgb", 7, frame_id="cam")),
        ("/test/abstract", codecs.encode_sensation(rng.standard_normal(4).astype(np.float32), "abstract")),
        ("/test/metrics", codecs.encode_metrics({"Q_p": 0.0123, "Q_h": 1 / 3, "step": 7}, "sm_evaluator", "ok")),
        ("/test/world", codecs.encode_world_description(dict(
            world="arm", joint_names=["joint1", "joint2", "joint3"], motor_low=[-3.14159, -3.14159, -3.14159],
            motor_high=[3.14159, 3.14159, 3.14159], sensation_kind="distance", sensation_size=10))),
        ("/test/probe", codecs.encode_matrix(rng.standard_normal((125, 3)).astype(np.float32), "probe", "motor")),
        ("/test/markers", codecs.encode_markers([
            {"ns": "lines", "type": "line_list", "points": rng.standard_normal((6, 3)), "colors": rng.uniform(0, 1, (6, 4)),
             "scale": (0.1, 0.0, 0.0)},
            {"ns": "dots", "type": "sphere_list", "points": rng.standard_normal((5, 2)), "color": (1.0, 0.5, 0.0)},
            {"ns": "label", "type": "text", "text": "step 7  Q_p 0.01", "position": (1.0, 2.0, 0.0)},
            {"ns": "sensor", "type": "sphere", "position": (0.5, -0.5, 0.0), "scale": (0.2, 0.2, 0.2)},
        ], "sm_world", 987654321)),
        ("/test/cloud", codecs.encode_point_cloud(rng.standard_normal((17, 3)).astype(np.float32),
                                                  rng.uniform(0, 1, (17, 3)), "sm_encoding", 11)),
    ]
    return out
