"""The robot tests' shared case: a two-joint arm's config, overridable section by section."""
from __future__ import annotations

from sm_sim.robot import robot_config_from_dict

MS = 1_000_000
NAMES = ["j1", "j2"]


def config(**over):
    d = {"joints": {"names": NAMES, "low": [-1.0, -1.0], "high": [1.0, 1.0], "max_velocity": 10.0},
         "command": {"topic": "/arm/joint_trajectory", "type": "trajectory", "time_from_start": 0.02},
         "sensation": {"topic": "/scan", "type": "LaserScan", "size": 3},
         "settle": {"position_tolerance": 0.01, "velocity_threshold": 0.05, "settle_time": 0.010,
                    "timeout": 1.0, "sensation_timeout": 0.5}}
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(d.get(k), dict):
            d[k] = {**d[k], **v}
        else:
            d[k] = v
    return robot_config_from_dict(d)
