"""Canonical CDR serialization of ROS 2 messages, byte-identical to what DDS delivers.

``rclpy.serialization.serialize_message`` was seen to return buffers with uninitialised
padding and trailing bytes (e.g. 8 more bytes for a JointState than a subscription
receives), which strict CDR readers reject. Whatever the project serializes itself
(datasets or bags written offline) goes through :func:`serialize` instead: plain XCDR1
little-endian, zero padding, driven by the message's own rosidl introspection.
Deserialization is left to ``rclpy.serialization.deserialize_message``, which reads both.
"""
from __future__ import annotations

import re
import struct
from typing import Any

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
