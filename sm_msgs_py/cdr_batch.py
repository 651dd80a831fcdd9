"""Many CDR payloads of one type read at once: how the offline pairing reads a bag's joint states and scans.

Why: a driver's joint states (and a scanner's scans) keep one layout message after message (the
same frame, joint names and sequence lengths); only the stamps and the values change. Payloads of
one length whose layout bytes equal a template's (the first of them, read by :func:`cdr.read`) are
rows of one byte matrix, and their stamps and arrays are columns of it, read for every row at once
(a joint state took 6 us alone). Any other payload is read alone by :func:`cdr.read`. Either way
the values are the same, value for value; only the arrays are rows of a new matrix, not views of
the payload.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import Any, Callable, Optional, Sequence

import numpy as np

from . import cdr

MIN_GROUP = 8          # fewer payloads of one length are read one by one
ROWS_MADE = 256        # a group's rows made as values together (Group.value)
_U32 = struct.Struct("<I")


def _seq(buf: bytes, pos: int, size: int) -> tuple[int, int, int]:
    """(data start, count, end) of a primitive sequence at ``pos`` (CDR alignment as cdr reads it)."""
    pos = cdr._align(pos, 4)
    (n,) = _U32.unpack_from(buf, pos)
    pos += 4
    if n:
        pos = cdr._align(pos, size)
    return pos, n, pos + n * size


def _joint_state_layout(buf: bytes) -> list[tuple[str, int, int, str]]:
    """The data fields of a JointState payload: (name, start, end, dtype); the rest is layout."""
    _, _, pos = cdr._header(buf)
    _, pos = cdr._strings(buf, pos)
    fields = [("sec", 4, 8, "<i4"), ("nanosec", 8, 12, "<u4")]
    for name in ("position", "velocity", "effort"):
        start, _, pos = _seq(buf, pos, 8)
        fields.append((name, start, pos, "<f8"))
    return fields


def _laser_scan_layout(buf: bytes) -> list[tuple[str, int, int, str]]:
    _, _, pos = cdr._header(buf)
    pos = cdr._align(pos, 4)
    fields = [("sec", 4, 8, "<i4"), ("nanosec", 8, 12, "<u4"), ("seven", pos, pos + 28, "<f4")]
    pos += 28
    for name in ("ranges", "intensities"):
        start, _, pos = _seq(buf, pos, 4)
        fields.append((name, start, pos, "<f4"))
    return fields


def _stamp_ns(cols: dict) -> np.ndarray:
    """Header stamps in ns, as cdr reads them (sec is signed)."""
    return cols["sec"][:, 0].astype(np.int64) * 1_000_000_000 + cols["nanosec"][:, 0]


def _stamps(cols: dict) -> list[int]:
    return _stamp_ns(cols).tolist()


def _joint_state_rows(template: cdr.JointStateData, cols: dict) -> list:
    stamps = _stamps(cols)
    frame, names = template.frame_id, template.name
    return [cdr.JointStateData(s, frame, list(names), p, v, e)
            for s, p, v, e in zip(stamps, cols["position"], cols["velocity"], cols["effort"])]


def _laser_scan_rows(template: cdr.LaserScanData, cols: dict) -> list:
    stamps = _stamps(cols)
    frame = template.frame_id
    return [cdr.LaserScanData(s, frame, *seven, r, i)
            for s, seven, r, i in zip(stamps, cols["seven"].tolist(), cols["ranges"], cols["intensities"])]


def _point_stamped_layout(buf: bytes) -> list[tuple[str, int, int, str]]:
    _, _, pos = cdr._header(buf)
    pos = cdr._align(pos, 8)
    return [("sec", 4, 8, "<i4"), ("nanosec", 8, 12, "<u4"), ("xyz", pos, pos + 24, "<f8")]


def _point_stamped_rows(template: cdr.PointStampedData, cols: dict) -> list:
    frame = template.frame_id
    return [cdr.PointStampedData(s, frame, *xyz) for s, xyz in zip(_stamps(cols), cols["xyz"].tolist())]


_BATCHED: dict[str, tuple[Callable, Callable]] = {
    "sensor_msgs/msg/JointState": (_joint_state_layout, _joint_state_rows),
    "sensor_msgs/msg/LaserScan": (_laser_scan_layout, _laser_scan_rows),
    "geometry_msgs/msg/PointStamped": (_point_stamped_layout, _point_stamped_rows),
}


BATCHED_TYPES = frozenset(_BATCHED)


@dataclass
class Group:
    """Payloads of one layout: their places in the input, the first one read (``template``: its
    frame, names, ...), and each data field as a column (one row per payload)."""
    index: list[int]
    template: Any
    cols: dict[str, np.ndarray]
    type_name: str = ""
    _rows: dict = field(default_factory=dict, repr=False)   # rows made so far, ROWS_MADE at a time

    def value(self, j: int) -> Any:
        """Row ``j`` as :func:`cdr.read` gives it (its arrays: rows of the columns). Made with the
        rows around it: whoever needs one row of a group mostly needs its neighbours too."""
        start = j - j % ROWS_MADE
        rows = self._rows.get(start)
        if rows is None:
            part = {k: c[start:start + ROWS_MADE] for k, c in self.cols.items()}
            rows = self._rows[start] = _BATCHED[self.type_name][1](self.template, part)
        return rows[j - start]

    def stamps(self) -> np.ndarray:
        """Header stamps in ns (sec is signed), as cdr reads them."""
        return _stamp_ns(self.cols)


def _one(raw: bytes, type_name: str) -> Any:
    try:
        return cdr.read(raw, type_name)
    except ValueError as exc:
        return exc


def read_columns(raws: Sequence[bytes], type_name: str) -> tuple[list[Group], dict[int, Any]]:
    """The payloads as column groups where they share a layout, and the rest read alone: ``{place:
    cdr.read's value, or its ValueError, or None}`` (another encapsulation: rclpy reads it)."""
    batched = _BATCHED.get(type_name)
    lengths = np.fromiter(map(len, raws), np.int64, len(raws))
    groups: list[Group] = []
    alone: dict[int, Any] = {}
    for length in np.unique(lengths).tolist():
        idx = np.flatnonzero(lengths == length).tolist()
        group = _group([raws[i] for i in idx], type_name, batched[0]) if batched and len(idx) >= MIN_GROUP else None
        kept = set()
        if group is not None:
            keep, template, cols = group
            groups.append(Group([idx[j] for j in keep], template, cols, type_name))
            kept = set(groups[-1].index)
        for i in idx:
            if i not in kept:
                alone[i] = _one(raws[i], type_name)
    return groups, alone


def read_many(raws: Sequence[bytes], type_name: str) -> list[Any]:
    """What ``[cdr.read(r, type_name) for r in raws]`` gives, in order, with a payload that does not
    parse given as its ValueError (in its place, not raised): the caller decides when it counts."""
    out: list[Any] = [None] * len(raws)
    groups, alone = read_columns(raws, type_name)
    for g in groups:
        for i, v in zip(g.index, _BATCHED[type_name][1](g.template, g.cols)):
            out[i] = v
    for i, v in alone.items():
        out[i] = v
    return out


def _group(group: list[bytes], type_name: str, layout: Callable) -> Optional[tuple[list[int], Any, dict]]:
    """Payloads of one length: (places of those whose layout bytes equal the first's, the first
    read, their columns), or None when the first does not read."""
    template = _one(group[0], type_name)
    if template is None or isinstance(template, ValueError):
        return None
    try:
        fields = layout(bytes(group[0]))
    except (struct.error, ValueError):
        return None
    size = len(group[0])
    data = np.zeros(size, bool)
    for _, start, end, _ in fields:
        data[start:end] = True
    fixed = np.flatnonzero(~data)
    a = np.frombuffer(b"".join(group), np.uint8).reshape(len(group), size)
    keep = np.flatnonzero((a[:, fixed] == a[0, fixed]).all(axis=1))
    cols = {name: np.ascontiguousarray(a[keep, start:end]).view(dtype) for name, start, end, dtype in fields}
    return keep.tolist(), template, cols
