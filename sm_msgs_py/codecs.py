"""Codecs between the contract's standard messages and numpy values.

Every encoder has a decoder that returns exactly what was encoded (float32 arrays stay
bit-identical, float64 joint positions too). Every decoder validates and raises
:class:`ContractError` naming the field and the value; none truncates, pads or guesses.

Labelled arrays (``std_msgs/Float32MultiArray``) follow one convention, used for
transitions, translations, probe grids, encodings and motor batches::

    layout.dim[0]   = (row_label, N, N * W)          # rows, e.g. "transition" or "probe"
    layout.dim[1:]  = (block_label, w_i, w_i)        # consecutive column blocks of a row
    layout.data_offset = 0, data = N rows of W = sum(w_i) float32, row-major

A plain N x d matrix is the one-block case, which is also the standard row-major layout.
"""
from __future__ import annotations

import array
import json
import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import Image, JointState, LaserScan
from std_msgs.msg import Float32MultiArray, MultiArrayDimension, String

from .errors import ContractError

TRANSITION_BLOCKS = ("m_t", "s_t", "m_t1", "s_t1")
TRANSLATION_BLOCKS = ("translation_t", "translation_t1")
SENSATION_KINDS = ("abstract", "distance", "rgb")
RGB_ENCODING = "32FC3"
WORLD_DESCRIPTION_VERSION = 1


from .fields import _as_f32, _check_type, _f32, _f32_array, _finite, stamp_from_ns, stamp_to_ns  # noqa: F401
from .markers import (CLOUD_FIELDS, CLOUD_POINT_STEP, MARKER_TYPES, decode_markers,  # noqa: F401
                      decode_point_cloud, encode_markers, encode_point_cloud)

# ---------------------------------------------------------------- labelled arrays
def encode_blocks(row_label: str, blocks: Sequence[tuple[str, Any]]) -> Float32MultiArray:
    """Float32MultiArray of N rows made of labelled column blocks (see module doc)."""
    if not blocks:
        raise ContractError("blocks", blocks, "at least one block is required")
    arrays = [_as_f32(label, values, 2) for label, values in blocks]
    n = arrays[0].shape[0]
    for (label, _), arr in zip(blocks, arrays):
        if arr.shape[0] != n:
            raise ContractError(label, arr.shape, f"has {arr.shape[0]} rows, {blocks[0][0]} has {n}")
    widths = [a.shape[1] for a in arrays]
    total = sum(widths)
    msg = Float32MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=row_label, size=n, stride=n * total)] + [
        MultiArrayDimension(label=label, size=w, stride=w) for (label, _), w in zip(blocks, widths)
    ]
    msg.layout.data_offset = 0
    msg.data = _f32_array(np.concatenate(arrays, axis=1) if len(arrays) > 1 else arrays[0])
    return msg


def decode_blocks(msg: Any, row_label: str, block_labels: Sequence[str],
                  widths: Mapping[str, int] | None = None) -> dict[str, np.ndarray]:
    """Inverse of :func:`encode_blocks`; validates labels, sizes, strides and values."""
    _check_type(msg, Float32MultiArray)
    dims = list(msg.layout.dim)
    labels = [d.label for d in dims]
    expected = [row_label, *block_labels]
    if labels != expected:
        raise ContractError("layout.dim.label", labels, f"expected {expected}")
    if msg.layout.data_offset != 0:
        raise ContractError("layout.data_offset", msg.layout.data_offset, "must be 0")
    n = dims[0].size
    if n == 0:
        raise ContractError(f"layout.dim[{row_label}].size", n, "empty array")
    block_widths = []
    for d in dims[1:]:
        if d.size == 0:
            raise ContractError(f"layout.dim[{d.label}].size", d.size, "empty block")
        if d.stride != d.size:
            raise ContractError(f"layout.dim[{d.label}].stride", d.stride, f"must equal its size {d.size}")
        if widths and d.label in widths and d.size != widths[d.label]:
            raise ContractError(f"layout.dim[{d.label}].size", d.size, f"expected {widths[d.label]}")
        block_widths.append(d.size)
    total = sum(block_widths)
    if dims[0].stride != n * total:
        raise ContractError(f"layout.dim[{row_label}].stride", dims[0].stride, f"expected {n} x {total} = {n * total}")
    data = np.frombuffer(msg.data, dtype=np.float32) if isinstance(msg.data, array.array) \
        else np.asarray(msg.data, dtype=np.float32)
    if data.size != n * total:
        raise ContractError("data", f"{data.size} values", f"layout says {n} x {total} = {n * total}")
    table = data.reshape(n, total)
    out: dict[str, np.ndarray] = {}
    start = 0
    for label, w in zip(block_labels, block_widths):
        block = np.array(table[:, start:start + w])
        _finite(label, block)
        out[label] = block
        start += w
    return out


def encode_matrix(values: Any, row_label: str, col_label: str) -> Float32MultiArray:
    """N x d matrix (probe grid, probe positions, encodings, motor batches)."""
    return encode_blocks(row_label, [(col_label, values)])


def decode_matrix(msg: Any, row_label: str, col_label: str, cols: int | None = None) -> np.ndarray:
    widths = {col_label: cols} if cols is not None else None
    return decode_blocks(msg, row_label, [col_label], widths)[col_label]


@dataclass(frozen=True)
class Transitions:
    """A batch of paired transitions (m_t, s_t) -> (m_t1, s_t1), float32 rows."""
    m_t: np.ndarray
    s_t: np.ndarray
    m_t1: np.ndarray
    s_t1: np.ndarray

    def __len__(self) -> int:
        return int(self.m_t.shape[0])


def encode_transitions(m_t: Any, s_t: Any, m_t1: Any, s_t1: Any) -> Float32MultiArray:
    m_t, m_t1 = np.asarray(m_t), np.asarray(m_t1)
    s_t, s_t1 = np.asarray(s_t), np.asarray(s_t1)
    if m_t.shape != m_t1.shape:
        raise ContractError("m_t1", m_t1.shape, f"must have the shape of m_t {m_t.shape}")
    if s_t.shape != s_t1.shape:
        raise ContractError("s_t1", s_t1.shape, f"must have the shape of s_t {s_t.shape}")
    return encode_blocks("transition", list(zip(TRANSITION_BLOCKS, (m_t, s_t, m_t1, s_t1))))


def decode_transitions(msg: Any, motor_dim: int | None = None, sensation_dim: int | None = None) -> Transitions:
    widths: dict[str, int] = {}
    if motor_dim is not None:
        widths.update(m_t=motor_dim, m_t1=motor_dim)
    if sensation_dim is not None:
        widths.update(s_t=sensation_dim, s_t1=sensation_dim)
    blocks = decode_blocks(msg, "transition", TRANSITION_BLOCKS, widths)
    if blocks["m_t"].shape != blocks["m_t1"].shape:
        raise ContractError("layout.dim[m_t1].size", blocks["m_t1"].shape[1], f"must equal m_t's {blocks['m_t'].shape[1]}")
    if blocks["s_t"].shape != blocks["s_t1"].shape:
        raise ContractError("layout.dim[s_t1].size", blocks["s_t1"].shape[1], f"must equal s_t's {blocks['s_t'].shape[1]}")
    return Transitions(**blocks)


def encode_translations(translation_t: Any, translation_t1: Any) -> Float32MultiArray:
    """Ground-truth environment translation of each transition row, aligned with /sm/transitions."""
    return encode_blocks("transition", list(zip(TRANSLATION_BLOCKS, (translation_t, translation_t1))))


def decode_translations(msg: Any) -> tuple[np.ndarray, np.ndarray]:
    b = decode_blocks(msg, "transition", TRANSLATION_BLOCKS)
    return b["translation_t"], b["translation_t1"]


def encode_motor_batch(motors: Any) -> Float32MultiArray:
    """K motor commands in one message (columns in the world description's joint order)."""
    return encode_matrix(motors, "command", "motor")


def decode_motor_batch(msg: Any, motor_dim: int | None = None) -> np.ndarray:
    return decode_matrix(msg, "command", "motor", motor_dim)


# ---------------------------------------------------------------- motor states
def encode_motor_state(positions: Any, joint_names: Sequence[str], stamp_ns: int | None = None) -> JointState:
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim != 1 or pos.size == 0:
        raise ContractError("position", pos.shape, "expected a non-empty 1-D vector")
    if len(joint_names) != pos.size:
        raise ContractError("name", list(joint_names), f"{len(joint_names)} names for {pos.size} positions")
    _finite("position", pos)
    msg = JointState()
    if stamp_ns is not None:
        msg.header.stamp = stamp_from_ns(stamp_ns)
    msg.name = list(joint_names)
    msg.position = array.array("d", pos.tobytes())
    return msg


def decode_motor_state(msg: Any, joint_names: Sequence[str] | None = None,
                       low: Any = None, high: Any = None) -> np.ndarray:
    """Joint positions in ``joint_names`` order (names must match exactly, same order)."""
    _check_type(msg, JointState)
    names = list(msg.name)
    pos = np.array(msg.position, dtype=np.float64)
    if pos.size == 0:
        raise ContractError("position", [], "empty")
    if joint_names is not None and names != list(joint_names):
        raise ContractError("name", names, f"expected {list(joint_names)}")
    if names and len(names) != pos.size:
        raise ContractError("position", f"{pos.size} values", f"for {len(names)} joint names")
    _finite("position", pos)
    if low is not None or high is not None:
        for name, bound in (("low", low), ("high", high)):
            if bound is not None and np.ndim(bound) and np.size(bound) != pos.size:
                raise ContractError("position", f"{pos.size} values", f"the motor range has {np.size(bound)} joints")
        lo = np.broadcast_to(np.asarray(-np.inf if low is None else low, dtype=np.float64), pos.shape)
        hi = np.broadcast_to(np.asarray(np.inf if high is None else high, dtype=np.float64), pos.shape)
        out = (pos < lo) | (pos > hi)
        if out.any():
            i = int(np.flatnonzero(out)[0])
            label = names[i] if names else str(i)
            raise ContractError(f"position[{label}]", float(pos[i]), f"outside the motor range [{lo[i]}, {hi[i]}]")
    return pos


# ---------------------------------------------------------------- sensations
def encode_sensation(values: Any, kind: str, stamp_ns: int | None = None, frame_id: str = "sensor",
                     angle_min: float = 0.0, angle_max: float | None = None, range_max: float = 1e3) -> Any:
    """A sensation as LaserScan ("distance"), 1 x P Image 32FC3 ("rgb") or Float32MultiArray ("abstract")."""
    v = _as_f32("sensation", values, 1)
    if kind == "distance":
        msg = LaserScan()
        n = v.size
        # float32 fields: round here so a message equals itself after a CDR round trip.
        top = angle_max if angle_max is not None else angle_min + 2 * math.pi * (n - 1) / n
        msg.angle_min = _f32(angle_min)
        msg.angle_max = _f32(top)
        msg.angle_increment = _f32((top - angle_min) / (n - 1)) if n > 1 else 0.0
        msg.range_min = 0.0
        msg.range_max = _f32(range_max)
        msg.ranges = _f32_array(v)
    elif kind == "rgb":
        if v.size % 3:
            raise ContractError("sensation", v.size, "an RGB sensation needs 3 values per pixel")
        msg = Image()
        msg.height, msg.width = 1, v.size // 3
        msg.encoding = RGB_ENCODING
        msg.is_bigendian = 0
        msg.step = 12 * msg.width
        msg.data = array.array("B", v.astype("<f4").tobytes())
    elif kind == "abstract":
        return encode_matrix(v[None, :], "sample", "sensation")
    else:
        raise ContractError("sensation_kind", kind, f"must be one of {', '.join(SENSATION_KINDS)}")
    if stamp_ns is not None:
        msg.header.stamp = stamp_from_ns(stamp_ns)
    msg.header.frame_id = frame_id
    return msg


def decode_sensation(msg: Any, expected_size: int | None = None) -> np.ndarray:
    """Flat float32 sensation from any of the three carriers."""
    if isinstance(msg, LaserScan):
        v = np.frombuffer(msg.ranges, dtype=np.float32).copy()
        field_name = "ranges"
    elif isinstance(msg, Image):
        if msg.encoding != RGB_ENCODING:
            raise ContractError("encoding", msg.encoding, f"expected {RGB_ENCODING}")
        if msg.is_bigendian:
            raise ContractError("is_bigendian", msg.is_bigendian, "expected 0")
        if msg.height != 1 or msg.width == 0:
            raise ContractError("height x width", (msg.height, msg.width), "expected a 1 x P image, P > 0")
        if msg.step != 12 * msg.width:
            raise ContractError("step", msg.step, f"expected {12 * msg.width} for width {msg.width}")
        raw = bytes(msg.data)
        if len(raw) != msg.step * msg.height:
            raise ContractError("data", f"{len(raw)} bytes", f"expected {msg.step * msg.height}")
        v = np.frombuffer(raw, dtype="<f4").astype(np.float32)
        field_name = "data"
    elif isinstance(msg, Float32MultiArray):
        v = decode_matrix(msg, "sample", "sensation")
        if v.shape[0] != 1:
            raise ContractError("layout.dim[sample].size", v.shape[0], "expected 1")
        v = v[0]
        field_name = "data"
    else:
        raise ContractError("msg", type(msg).__name__, "expected LaserScan, Image or Float32MultiArray")
    if v.size == 0:
        raise ContractError(field_name, [], "empty sensation")
    if expected_size is not None and v.size != expected_size:
        raise ContractError(field_name, f"{v.size} values", f"expected {expected_size}")
    _finite(field_name, v)
    return v


# ---------------------------------------------------------------- metrics
def encode_metrics(values: Mapping[str, Any], name: str, message: str = "", hardware_id: str = "",
                   level: int = 0, stamp_ns: int | None = None) -> DiagnosticArray:
    """DiagnosticArray with one status; floats as repr() so they parse back exactly."""
    status = DiagnosticStatus(level=bytes([level]), name=name, message=message, hardware_id=hardware_id)
    kvs = []
    for key, value in values.items():
        if isinstance(value, (bool, np.bool_)):
            text = "1" if value else "0"
        elif isinstance(value, (int, np.integer)):
            text = str(int(value))
        elif isinstance(value, (float, np.floating)):
            text = repr(float(value))
        else:
            raise ContractError(f"values[{key}]", value, "metrics must be numbers")
        kvs.append(KeyValue(key=str(key), value=text))
    status.values = kvs
    msg = DiagnosticArray()
    if stamp_ns is not None:
        msg.header.stamp = stamp_from_ns(stamp_ns)
    msg.status = [status]
    return msg


def decode_metrics(msg: Any, name: str | None = None, required: Sequence[str] = ()) -> dict[str, float]:
    """Numbers of the first status (or of the status called ``name``)."""
    _check_type(msg, DiagnosticArray)
    statuses = [s for s in msg.status if name is None or s.name == name]
    if not statuses:
        raise ContractError("status.name", [s.name for s in msg.status], f"no status named {name!r}")
    out: dict[str, float] = {}
    for kv in statuses[0].values:
        try:
            out[kv.key] = float(kv.value)
        except ValueError:
            raise ContractError(f"values[{kv.key}]", kv.value, "not a number") from None
    missing = [k for k in required if k not in out]
    if missing:
        raise ContractError("values", sorted(out), f"missing {missing}")
    return out


# ---------------------------------------------------------------- world description
@dataclass(frozen=True)
class WorldDescription:
    """What every node needs to know about the world, and nothing that is ground truth."""
    world: str
    joint_names: tuple[str, ...]
    motor_low: tuple[float, ...]
    motor_high: tuple[float, ...]
    sensation_kind: str
    sensation_size: int
    seed: int = 0
    exploration: str = ""
    parameters: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"version": WORLD_DESCRIPTION_VERSION, "world": self.world, "seed": self.seed,
                "exploration": self.exploration, "joint_names": list(self.joint_names),
                "motor_low": list(self.motor_low), "motor_high": list(self.motor_high),
                "sensation_kind": self.sensation_kind, "sensation_size": self.sensation_size,
                "parameters": self.parameters}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "WorldDescription":
        if not isinstance(d, Mapping):
            raise ContractError("world_description", type(d).__name__, "expected a JSON object")
        for key in ("world", "joint_names", "motor_low", "motor_high", "sensation_kind", "sensation_size"):
            if key not in d:
                raise ContractError(key, None, "missing from the world description")
        names = d["joint_names"]
        if not isinstance(names, list) or not names or not all(isinstance(n, str) and n for n in names):
            raise ContractError("joint_names", names, "expected a non-empty list of non-empty strings")
        if len(set(names)) != len(names):
            raise ContractError("joint_names", names, "names must be unique")
        bounds = {}
        for key in ("motor_low", "motor_high"):
            v = d[key]
            def finite(x: Any) -> bool:
                try:
                    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(float(x))
                except OverflowError:
                    return False
            if not isinstance(v, list) or len(v) != len(names) or not all(finite(x) for x in v):
                raise ContractError(key, v, f"expected {len(names)} finite numbers")
            bounds[key] = tuple(float(x) for x in v)
        for i, (lo, hi) in enumerate(zip(bounds["motor_low"], bounds["motor_high"])):
            if not lo < hi:
                raise ContractError(f"motor_high[{names[i]}]", hi, f"must exceed motor_low {lo}")
        if d["sensation_kind"] not in SENSATION_KINDS:
            raise ContractError("sensation_kind", d["sensation_kind"], f"must be one of {', '.join(SENSATION_KINDS)}")
        size = d["sensation_size"]
        if not isinstance(size, int) or isinstance(size, bool) or size <= 0:
            raise ContractError("sensation_size", size, "expected a positive integer")
        if d["sensation_kind"] == "rgb" and size % 3:
            raise ContractError("sensation_size", size, "an RGB sensation needs 3 values per pixel")
        if not isinstance(d.get("world"), str) or not d["world"]:
            raise ContractError("world", d.get("world"), "expected a non-empty string")
        seed = d.get("seed", 0)
        if not isinstance(seed, int) or isinstance(seed, bool):
            raise ContractError("seed", seed, "expected an integer")
        params = d.get("parameters", {})
        if not isinstance(params, dict):
            raise ContractError("parameters", params, "expected a JSON object")
        return cls(world=d["world"], joint_names=tuple(names), motor_low=bounds["motor_low"],
                   motor_high=bounds["motor_high"], sensation_kind=d["sensation_kind"], sensation_size=size,
                   seed=seed, exploration=str(d.get("exploration", "")), parameters=params)


def encode_world_description(desc: WorldDescription | Mapping[str, Any]) -> String:
    if not isinstance(desc, WorldDescription):
        desc = WorldDescription.from_dict(desc)
    return String(data=json.dumps(desc.to_dict(), sort_keys=True))


def decode_world_description(msg: Any) -> WorldDescription:
    _check_type(msg, String)
    try:
        payload = json.loads(msg.data)
    except json.JSONDecodeError as exc:
        raise ContractError("data", msg.data[:60], f"not JSON ({exc.msg})") from None
    except (RecursionError, ValueError) as exc:  # absurd nesting, oversized numbers
        raise ContractError("data", msg.data[:60], f"not usable JSON ({type(exc).__name__})") from None
    return WorldDescription.from_dict(payload)
