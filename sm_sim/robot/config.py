"""The robot config: one YAML file describes a real arm to the bridge, the explorer and the launcher.

Pure (no ROS): loaded and validated here, every bad field raises :class:`RobotConfigError`
naming the field (dotted path) and the value. See README, "Connect your arm", for the reference.
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Optional

import numpy as np

from ..errors import SimConfigError

COMMAND_TYPES = {"trajectory": "trajectory_msgs/msg/JointTrajectory",
                 "forward": "std_msgs/msg/Float64MultiArray"}
SENSATION_TYPES = {"LaserScan": "distance", "Image": "rgb"}
IMAGE_ENCODINGS = ("rgb8", "bgr8", "mono8", "32FC3")
MOTOR_STATES = ("command", "measured")


class RobotConfigError(SimConfigError):
    """A bad robot config field; ``name`` is the dotted path (e.g. ``settle.timeout``)."""


@dataclass(frozen=True)
class GroundTruthConfig:
    """Optional source of the sensor's true position (``geometry_msgs/msg/PointStamped``)."""
    topic: str
    dims: int = 2                    # x, y (2) or x, y, z (3)
    held_out: int = 200              # visited states held out of training for Q_p / Q_h


@dataclass(frozen=True)
class RobotConfig:
    name: str
    joint_names: tuple[str, ...]
    low: np.ndarray
    high: np.ndarray
    command_topic: str
    command_type: str                # trajectory | forward
    time_from_start: float           # s, JointTrajectory point's time_from_start
    joint_state_topic: str
    sensation_topic: str
    sensation_type: str              # LaserScan | Image
    sensation_size: int
    no_return: Optional[float]       # value for an inf range (None: the scan's range_max)
    position_tolerance: np.ndarray   # rad, per joint
    velocity_threshold: float        # rad/s
    settle_time: float               # s the arm must stay within tolerance
    settle_timeout: float            # s from the command to settled, else the command is discarded
    sensation_timeout: float         # s from settled to a sensation stamped after it
    silent_warning: float            # s without any sensation before a warning
    motor_state: str = "command"     # the m of a transition: the command or the measured mean
    probe_per_joint: int = 8
    transitions_per_message: int = 100
    ground_truth: Optional[GroundTruthConfig] = None
    source: str = ""
    raw: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def sensation_kind(self) -> str:
        return SENSATION_TYPES[self.sensation_type]

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    def probe_grid(self) -> np.ndarray:
        """Regular grid strictly inside the joint limits: cell centres, first joint slowest."""
        axes = [lo + (np.arange(self.probe_per_joint) + 0.5) * (hi - lo) / self.probe_per_joint
                for lo, hi in zip(self.low, self.high)]
        grids = np.meshgrid(*axes, indexing="ij")
        return np.stack([g.ravel() for g in grids], axis=1)


# ------------------------------------------------------------------------ validation helpers
def _get(d: Mapping, key: str, path: str, default: Any = ...) -> Any:
    if not isinstance(d, Mapping):
        raise RobotConfigError(path, d, "expected a mapping")
    if key not in d:
        if default is ...:
            raise RobotConfigError(f"{path}.{key}" if path else key, None, "is required")
        return default
    return d[key]


def _number(path: str, value: Any, positive: bool = False, nonneg: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(float(value)):
        raise RobotConfigError(path, value, "must be a finite number")
    if positive and value <= 0:
        raise RobotConfigError(path, value, "must be positive")
    if nonneg and value < 0:
        raise RobotConfigError(path, value, "must be zero or positive")
    return float(value)


def _int(path: str, value: Any, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or int(value) < minimum:
        raise RobotConfigError(path, value, f"must be an integer >= {minimum}")
    return int(value)


def _topic(path: str, value: Any) -> str:
    if not isinstance(value, str) or not value or any(c.isspace() for c in value):
        raise RobotConfigError(path, value, "must be a topic name (non-empty, no spaces)")
    return value


def _choice(path: str, value: Any, choices) -> str:
    if value not in choices:
        raise RobotConfigError(path, value, f"must be one of {', '.join(choices)}")
    return value


def _vector(path: str, value: Any, n: int) -> np.ndarray:
    if isinstance(value, numbers.Real) and not isinstance(value, bool):
        value = [value] * n
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise RobotConfigError(path, value, f"must be a list of {n} numbers (one per joint)")
    return np.array([_number(f"{path}[{i}]", v) for i, v in enumerate(value)], dtype=np.float64)


def robot_config_from_dict(d: Mapping[str, Any], source: str = "") -> RobotConfig:
    """Validate a parsed robot config (see README, "Connect your arm")."""
    if not isinstance(d, Mapping):
        raise RobotConfigError("robot config", type(d).__name__, "expected a YAML mapping")
    known = {"name", "joints", "command", "joint_states", "sensation", "settle", "ground_truth", "probe",
             "transitions_per_message", "motor_state"}
    for key in d:
        if key not in known:
            raise RobotConfigError(str(key), d[key], f"unknown key (known: {', '.join(sorted(known))})")
    joints = _get(d, "joints", "")
    names = _get(joints, "names", "joints")
    if (not isinstance(names, list) or not names or not all(isinstance(n, str) and n for n in names)
            or len(set(names)) != len(names)):
        raise RobotConfigError("joints.names", names, "must be a non-empty list of unique joint names")
    n = len(names)
    low = _vector("joints.low", _get(joints, "low", "joints"), n)
    high = _vector("joints.high", _get(joints, "high", "joints"), n)
    for i in range(n):
        if not low[i] < high[i]:
            raise RobotConfigError(f"joints.high[{i}]", float(high[i]), f"must exceed joints.low[{i}]={low[i]}")
    cmd = _get(d, "command", "")
    command_type = _choice("command.type", _get(cmd, "type", "command", "trajectory"), tuple(COMMAND_TYPES))
    time_from_start = _number("command.time_from_start", _get(cmd, "time_from_start", "command", 1.0), nonneg=True)
    command_topic = _topic("command.topic", _get(cmd, "topic", "command"))
    js = _get(d, "joint_states", "", {"topic": "/joint_states"})
    sens = _get(d, "sensation", "")
    stype = _choice("sensation.type", _get(sens, "type", "sensation", "LaserScan"), tuple(SENSATION_TYPES))
    size = _int("sensation.size", _get(sens, "size", "sensation"))
    if stype == "Image" and size % 3:
        raise RobotConfigError("sensation.size", size, "an Image sensation is RGB: 3 values per pixel")
    no_return = _get(sens, "no_return", "sensation", None)
    if no_return is not None:
        no_return = _number("sensation.no_return", no_return, nonneg=True)
    st = _get(d, "settle", "", {})
    tol = _vector("settle.position_tolerance", _get(st, "position_tolerance", "settle", 0.01), n)
    if np.any(tol <= 0):
        raise RobotConfigError("settle.position_tolerance", tol.tolist(), "must be positive")
    gt = _get(d, "ground_truth", "", None)
    ground_truth = None
    if gt is not None:
        ground_truth = GroundTruthConfig(
            topic=_topic("ground_truth.topic", _get(gt, "topic", "ground_truth")),
            dims=_int("ground_truth.dims", _get(gt, "dims", "ground_truth", 2), 2),
            held_out=_int("ground_truth.held_out", _get(gt, "held_out", "ground_truth", 200), 2))
        if ground_truth.dims > 3:
            raise RobotConfigError("ground_truth.dims", ground_truth.dims, "must be 2 (x, y) or 3 (x, y, z)")
    probe = _get(d, "probe", "", {})
    return RobotConfig(
        name=str(_get(d, "name", "", "robot")), joint_names=tuple(names), low=low, high=high,
        command_topic=command_topic, command_type=command_type, time_from_start=time_from_start,
        joint_state_topic=_topic("joint_states.topic", _get(js, "topic", "joint_states", "/joint_states")),
        sensation_topic=_topic("sensation.topic", _get(sens, "topic", "sensation")),
        sensation_type=stype, sensation_size=size, no_return=no_return,
        position_tolerance=tol,
        velocity_threshold=_number("settle.velocity_threshold", _get(st, "velocity_threshold", "settle", 0.05),
                                   positive=True),
        settle_time=_number("settle.settle_time", _get(st, "settle_time", "settle", 0.1), nonneg=True),
        settle_timeout=_number("settle.timeout", _get(st, "timeout", "settle", 5.0), positive=True),
        sensation_timeout=_number("settle.sensation_timeout", _get(st, "sensation_timeout", "settle", 1.0),
                                  positive=True),
        silent_warning=_number("settle.silent_warning", _get(st, "silent_warning", "settle", 2.0), positive=True),
        motor_state=_choice("motor_state", d.get("motor_state", "command"), MOTOR_STATES),
        probe_per_joint=_int("probe.per_joint", _get(probe, "per_joint", "probe", 8)),
        transitions_per_message=_int("transitions_per_message", d.get("transitions_per_message", 100)),
        ground_truth=ground_truth, source=source, raw=dict(d))


def load_robot_config(path: str | Path) -> RobotConfig:
    """Read and validate a robot config YAML file."""
    import yaml

    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise RobotConfigError("robot config", str(p), f"cannot be read ({exc.strerror or exc})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise RobotConfigError("robot config", str(p), f"is not valid YAML ({exc})") from None
    return robot_config_from_dict(data, source=str(p))
