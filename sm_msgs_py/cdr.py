"""Canonical CDR serialization of ROS 2 messages, byte-identical to what DDS delivers.

``rclpy.serialization.serialize_message`` was seen to return buffers with uninitialised
padding and trailing bytes (e.g. 8 more bytes for a JointState than a subscription
receives), which strict CDR readers reject. Whatever the project serializes itself
(datasets or bags written offline) goes through :func:`serialize` instead: plain XCDR1
little-endian, zero padding, driven by the message's own rosidl introspection.
Deserialization is left to ``rclpy.serialization.deserialize_message``, which reads both, except
for the four standard types a robot bag is mostly made of (:func:`read`, below).
"""
from __future__ import annotations

import re
import struct
from typing import Any, Callable, NamedTuple, Optional

import numpy as np

CDR_LE_HEADER = b"\x00\x01\x00\x00"
_PRIMITIVES: dict[str, tuple[str, int]] = {
    "boolean": ("?", 1), "byte": ("B", 1), "char": ("B", 1), "octet": ("B", 1),
    "uint8": ("B", 1), "int8": ("b", 1), "uint16": ("H", 2), "int16": ("h", 2),
    "uint32": ("I", 4), "int32": ("i", 4), "uint64": ("Q", 8), "int64": ("q", 8),
    "float": ("f", 4), "double": ("d", 8),
}
_SEQ = re.compile(r"^sequence<(.+?)(?:,\s*\d+)?>$")
_ARR = re.compile(r"^(.+)\[(\d+)\]$")
_BOUNDED_STR = re.compile(r"^string<\d+>$")


class _Writer:
    def __init__(self) -> None:
        self.buf = bytearray()

    def align(self, n: int) -> None:
        pad = (-len(self.buf)) % n
        if pad:
            self.buf += b"\x00" * pad

    def primitive(self, kind: str, value: Any) -> None:
        code, size = _PRIMITIVES[kind]
        self.align(size)
        if isinstance(value, (bytes, bytearray)):
            value = value[0]
        self.buf += struct.pack("<" + code, value)

    def primitives(self, kind: str, values: Any) -> None:
        code, size = _PRIMITIVES[kind]
        if len(values) == 0:
            return
        self.align(size)
        if size == 1 and isinstance(values, (bytes, bytearray)):
            self.buf += bytes(values)
            return
        self.buf += np.asarray(values, dtype="<" + code).tobytes()

    def string(self, value: str) -> None:
        raw = value.encode("utf-8") + b"\x00"
        self.primitive("uint32", len(raw))
        self.buf += raw


def _write_value(w: _Writer, type_str: str, value: Any) -> None:
    if type_str in _PRIMITIVES:
        w.primitive(type_str, value)
        return
    if type_str == "string" or _BOUNDED_STR.match(type_str):
        w.string(value)
        return
    seq = _SEQ.match(type_str)
    if seq:
        inner = seq.group(1)
        w.primitive("uint32", len(value))
        _write_many(w, inner, value)
        return
    arr = _ARR.match(type_str)
    if arr:
        _write_many(w, arr.group(1), value)
        return
    if "/" in type_str:
        _write_message(w, value)
        return
    raise TypeError(f"field type {type_str!r} is not supported by the CDR writer")


def _write_many(w: _Writer, inner: str, values: Any) -> None:
    if inner in _PRIMITIVES:
        w.primitives(inner, values)
    else:
        for v in values:
            _write_value(w, inner, v)


def _write_message(w: _Writer, msg: Any) -> None:
    fields = msg.get_fields_and_field_types()
    if not fields:  # empty message: one dummy uint8, as rosidl generates
        w.primitive("uint8", 0)
        return
    for name, type_str in fields.items():
        _write_value(w, type_str, getattr(msg, name))


def serialize(msg: Any) -> bytes:
    """CDR bytes of ``msg`` (encapsulation header included), as a DDS subscription gets them."""
    w = _Writer()
    _write_message(w, msg)
    w.align(4)  # Fast DDS pads the payload with zeros to a multiple of 4 bytes
    return CDR_LE_HEADER + bytes(w.buf)


# ---------------------------------------------------------------- fast reading of the robot's streams
# rclpy's deserializer builds a Python message per sample (the message, its header, its stamp, each
# field): most of the CPU of pairing a robot bag offline, whose messages are nearly all joint states,
# scans, images and points. These readers take the values straight from the little-endian CDR
# bytes (numpy views into the payload, no copy); the suite checks them against rclpy's.
_STAMP = struct.Struct("<iI")
_U32 = struct.Struct("<I")
_F32X7 = struct.Struct("<7f")
_F64X3 = struct.Struct("<3d")
CDR_LE_ID = CDR_LE_HEADER[:2]       # plain XCDR1 little endian; anything else goes to rclpy


class JointStateData(NamedTuple):
    stamp_ns: int
    frame_id: str
    name: list
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


class LaserScanData(NamedTuple):
    stamp_ns: int
    frame_id: str
    angle_min: float
    angle_max: float
    angle_increment: float
    time_increment: float
    scan_time: float
    range_min: float
    range_max: float
    ranges: np.ndarray
    intensities: np.ndarray


class ImageData(NamedTuple):
    stamp_ns: int
    frame_id: str
    height: int
    width: int
    encoding: str
    is_bigendian: int
    step: int
    data: np.ndarray


class PointStampedData(NamedTuple):
    stamp_ns: int
    frame_id: str
    x: float
    y: float
    z: float


def _align(pos: int, n: int) -> int:
    """Alignment counts from the end of the 4-byte encapsulation header."""
    return pos + (-(pos - 4)) % n


def _string(buf: bytes, pos: int) -> tuple[str, int]:
    pos = _align(pos, 4)
    (n,) = _U32.unpack_from(buf, pos)
    if n == 0 or pos + 4 + n > len(buf):
        raise ValueError(f"string of {n} bytes at byte {pos}")
    text = buf[pos + 4:pos + 3 + n]
    if b"\x00" in text:            # read as rclpy reads it: a C string ends at its first NUL
        text = text[:text.index(b"\x00")]
    return text.decode(), pos + 4 + n


def _strings(buf: bytes, pos: int) -> tuple[list, int]:
    pos = _align(pos, 4)
    (n,) = _U32.unpack_from(buf, pos)
    pos += 4
    out = []
    unpack, size = _U32.unpack_from, len(buf)
    for _ in range(n):               # _string, inlined: a JointState's names are most of its reading
        pos += (-(pos - 4)) % 4
        (k,) = unpack(buf, pos)
        if k == 0 or pos + 4 + k > size:
            raise ValueError(f"string of {k} bytes at byte {pos}")
        text = buf[pos + 4:pos + 3 + k]
        if b"\x00" in text:
            text = text[:text.index(b"\x00")]
        out.append(text.decode())
        pos += 4 + k
    return out, pos


def _array(buf: bytes, pos: int, dtype: str, size: int) -> tuple[np.ndarray, int]:
    pos = _align(pos, 4)
    (n,) = _U32.unpack_from(buf, pos)
    pos += 4
    if n:
        pos = _align(pos, size)
    if pos + n * size > len(buf):
        raise ValueError(f"sequence of {n} x {size} bytes at byte {pos}")
    return np.frombuffer(buf, dtype, n, pos), pos + n * size


def _header(buf: bytes) -> tuple[int, str, int]:
    sec, nanosec = _STAMP.unpack_from(buf, 4)
    frame, pos = _string(buf, 12)
    return sec * 1_000_000_000 + nanosec, frame, pos


_last_names: list = [-1, b"", [], 0]      # the last JointState's names: where they began, their bytes, the list, where they ended


def _names(buf: bytes, pos: int) -> tuple[list, int]:
    """A JointState's names; a driver sends the same ones every time, so the last message's bytes
    are compared first (one C-level compare instead of a string per joint). A copy of the list:
    callers may keep or change theirs."""
    start, raw, names, end = _last_names
    if start == pos and buf.startswith(raw, pos):
        return list(names), end
    names, end = _strings(buf, pos)
    _last_names[:] = [pos, bytes(buf[pos:end]), names, end]
    return list(names), end


def _read_joint_state(buf: bytes) -> JointStateData:
    stamp, frame, pos = _header(buf)
    name, pos = _names(buf, pos)
    position, pos = _array(buf, pos, "<f8", 8)
    velocity, pos = _array(buf, pos, "<f8", 8)
    effort, pos = _array(buf, pos, "<f8", 8)
    return JointStateData(stamp, frame, name, position, velocity, effort)


def _read_laser_scan(buf: bytes) -> LaserScanData:
    stamp, frame, pos = _header(buf)
    pos = _align(pos, 4)
    values = _F32X7.unpack_from(buf, pos)
    ranges, pos = _array(buf, pos + 28, "<f4", 4)
    intensities, pos = _array(buf, pos, "<f4", 4)
    return LaserScanData(stamp, frame, *values, ranges, intensities)


def _read_image(buf: bytes) -> ImageData:
    stamp, frame, pos = _header(buf)
    pos = _align(pos, 4)
    height, width = struct.unpack_from("<II", buf, pos)
    encoding, pos = _string(buf, pos + 8)
    is_bigendian = buf[pos]
    pos = _align(pos + 1, 4)
    (step,) = _U32.unpack_from(buf, pos)
    data, pos = _array(buf, pos + 4, "u1", 1)
    return ImageData(stamp, frame, height, width, encoding, is_bigendian, step, data)


def _read_point_stamped(buf: bytes) -> PointStampedData:
    stamp, frame, pos = _header(buf)
    pos = _align(pos, 8)
    return PointStampedData(stamp, frame, *_F64X3.unpack_from(buf, pos))


READERS: dict[str, Callable[[bytes], Any]] = {
    "sensor_msgs/msg/JointState": _read_joint_state,
    "sensor_msgs/msg/LaserScan": _read_laser_scan,
    "sensor_msgs/msg/Image": _read_image,
    "geometry_msgs/msg/PointStamped": _read_point_stamped,
}


def read(raw: bytes, type_name: str) -> Optional[Any]:
    """The values of a little-endian CDR payload of one of :data:`READERS`' types as a named tuple
    (arrays are read-only views into ``raw``), or None for another type or encapsulation (read
    those with rclpy). A payload too short for what it declares is a ValueError naming the byte."""
    reader = READERS.get(type_name)
    if reader is None or bytes(raw[:2]) != CDR_LE_ID:
        return None
    try:
        return reader(raw if isinstance(raw, bytes) else bytes(raw))
    except (struct.error, UnicodeDecodeError) as exc:
        raise ValueError(f"{len(raw)} bytes: {exc}") from None
