"""A run of a robot session's messages as arrays: what the batched pairing (:mod:`.batch`) reads.

The offline shell (``sm_sim.ros.robot_events``) fills it from a bag, in log-time order: one row per
message in ``kind``/``arrival``/``row``, the values in one table per kind. A message the arrays
cannot say exactly (a joint state split over messages or with a joint missing, an image, a payload
rclpy must read) is marked unusual: its command's interval goes to the Pairer message by message."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

COMMAND, JOINTS, FOREIGN, SENSATION, GROUND_TRUTH = range(5)   # FOREIGN: a joint state naming none of ours


@dataclass
class Events:
    kind: np.ndarray                 # int8 per message
    arrival: np.ndarray              # int64 log time (ns)
    row: np.ndarray                  # the message's row in its kind's table (a usual message's only)
    usual: np.ndarray                # bool: False sends its interval to the Pairer message by message
    targets: list = field(default_factory=list)          # COMMAND rows: targets in the config's joint order
    js_stamp: np.ndarray = None      # JOINTS and FOREIGN rows: header stamps (ns)
    js_pos: np.ndarray = None        # JOINTS rows: positions, config order (float64)
    js_vel: np.ndarray = None        # ... velocities (NaN where the message has none)
    sens_stamp: np.ndarray = None    # SENSATION rows: header stamps
    sens_values: np.ndarray = None   # ... the sensation (float32; a row of anything where not valid)
    sens_valid: np.ndarray = None
    gt_stamp: np.ndarray = None      # GROUND_TRUTH rows: header stamps
    gt_values: np.ndarray = None     # ... the position (float64, ground_truth.dims)
    gt_valid: np.ndarray = None

    def __len__(self) -> int:
        return int(self.kind.size)

    @staticmethod
    def empty_tables(n_joints: int, sensation_size: int, gt_dims: int) -> dict:
        """Tables with no rows, for a kind a run does not have."""
        return {"js_stamp": np.zeros(0, np.int64), "js_pos": np.zeros((0, n_joints)), "js_vel": np.zeros((0, n_joints)),
                "sens_stamp": np.zeros(0, np.int64), "sens_values": np.zeros((0, sensation_size), np.float32),
                "sens_valid": np.zeros(0, bool), "gt_stamp": np.zeros(0, np.int64),
                "gt_values": np.zeros((0, gt_dims)), "gt_valid": np.zeros(0, bool)}
