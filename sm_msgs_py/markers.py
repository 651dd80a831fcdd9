"""Codecs of the visualization messages (visualization_msgs/MarkerArray, sensor_msgs/PointCloud2)
that Foxglove and RViz draw; re-exported by :mod:`sm_msgs_py.codecs`, the one contract."""
from __future__ import annotations

import array
from typing import Any, Mapping, Sequence

import numpy as np

from .errors import ContractError
from .fields import _as_f32, _check_type, _f32, _finite, stamp_from_ns, stamp_to_ns


# ---------------------------------------------------------------- visualization
# Marker specs are plain mappings, so the pure cores (sm_sim, sm_learner) can build them without
# importing this package: {"ns", "type", "points" (n, 2|3), "colors" (n, 3|4) or "color" (3|4,),
# "scale" (3,), "position" (3,), "text", "id"}. Only the keys a type needs are required.
MARKER_TYPES = {"arrow": 0, "cube": 1, "sphere": 2, "cylinder": 3, "line_strip": 4, "line_list": 5,
                "cube_list": 6, "sphere_list": 7, "points": 8, "text": 9, "triangle_list": 11}
_MARKER_NAMES = {v: k for k, v in MARKER_TYPES.items()}
_LIST_TYPES = frozenset({"line_strip", "line_list", "cube_list", "sphere_list", "points", "triangle_list", "arrow"})
CLOUD_FIELDS = (("x", 0), ("y", 4), ("z", 8), ("rgb", 12))
CLOUD_POINT_STEP = 16


def _points3(field_name: str, values: Any) -> np.ndarray:
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] not in (2, 3):
        raise ContractError(field_name, arr.shape, "expected (n, 2) or (n, 3) points")
    _finite(field_name, arr)
    if arr.shape[1] == 2:
        arr = np.hstack([arr, np.zeros((arr.shape[0], 1))])
    return arr


def _rgba(field_name: str, values: Any, n: int | None = None) -> np.ndarray:
    arr = np.asarray(values, dtype=np.float64)
    single = arr.ndim == 1
    arr2 = arr[None, :] if single else arr
    if arr2.ndim != 2 or arr2.shape[1] not in (3, 4) or (n is not None and not single and arr2.shape[0] != n):
        raise ContractError(field_name, arr.shape, f"expected {n if n is not None else 'n'} x 3 or 4 colour values")
    _finite(field_name, arr2)
    if ((arr2 < 0) | (arr2 > 1)).any():
        raise ContractError(field_name, float(arr2[(arr2 < 0) | (arr2 > 1)][0]), "colour values must lie in [0, 1]")
    if arr2.shape[1] == 3:
        arr2 = np.hstack([arr2, np.ones((arr2.shape[0], 1))])
    return arr2[0] if single else arr2


def encode_markers(specs: Sequence[Mapping[str, Any]], frame_id: str, stamp_ns: int,
                   clear: bool = True) -> Any:
    """MarkerArray of marker specs (see above), all in ``frame_id`` and stamped ``stamp_ns``.

    With ``clear`` the array starts with a DELETEALL marker, so a viewer (or a bag seek) never
    keeps markers of an earlier picture. Marker ids count per namespace unless a spec gives one.
    """
    from geometry_msgs.msg import Point
    from std_msgs.msg import ColorRGBA
    from visualization_msgs.msg import Marker, MarkerArray

    stamp = stamp_from_ns(stamp_ns)
    out = MarkerArray()
    if clear:
        m = Marker(action=Marker.DELETEALL)
        m.header.stamp, m.header.frame_id = stamp, frame_id
        out.markers.append(m)
    ids: dict[str, int] = {}
    for i, spec in enumerate(specs):
        kind = spec.get("type")
        if kind not in MARKER_TYPES:
            raise ContractError(f"markers[{i}].type", kind, f"must be one of {', '.join(MARKER_TYPES)}")
        ns = str(spec.get("ns", ""))
        m = Marker(ns=ns, type=MARKER_TYPES[kind], action=Marker.ADD)
        m.id = int(spec["id"]) if "id" in spec else ids.get(ns, 0)
        ids[ns] = m.id + 1
        m.header.stamp, m.header.frame_id = stamp, frame_id
        m.pose.orientation.w = 1.0
        if "position" in spec:
            x, y, z = _points3(f"markers[{i}].position", [spec["position"]])[0]
            m.pose.position.x, m.pose.position.y, m.pose.position.z = x, y, z
        sx, sy, sz = (float(v) for v in spec.get("scale", (1.0, 1.0, 1.0)))
        m.scale.x, m.scale.y, m.scale.z = sx, sy, sz
        r, g, b, a = _rgba(f"markers[{i}].color", spec.get("color", (1.0, 1.0, 1.0, 1.0)))
        # ColorRGBA is float32: round here so a message equals itself after a CDR round trip
        m.color = ColorRGBA(r=_f32(r), g=_f32(g), b=_f32(b), a=_f32(a))
        if "points" in spec:
            pts = _points3(f"markers[{i}].points", spec["points"])
            if kind == "line_list" and len(pts) % 2:
                raise ContractError(f"markers[{i}].points", len(pts), "a line list needs pairs of points")
            if kind == "triangle_list" and len(pts) % 3:
                raise ContractError(f"markers[{i}].points", len(pts), "a triangle list needs triples of points")
            m.points = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in pts]
            if "colors" in spec:
                cols = _rgba(f"markers[{i}].colors", spec["colors"], len(pts))
                c32 = cols.astype(np.float32).astype(np.float64)
                m.colors = [ColorRGBA(r=float(c[0]), g=float(c[1]), b=float(c[2]), a=float(c[3])) for c in c32]
        elif kind in _LIST_TYPES:
            raise ContractError(f"markers[{i}].points", None, f"a {kind} marker needs points")
        if kind == "text":
            m.text = str(spec.get("text", ""))
        out.markers.append(m)
    return out


def decode_markers(msg: Any, frame_id: str | None = None) -> list[dict[str, Any]]:
    """Specs of a MarkerArray's ADD markers (the inverse of :func:`encode_markers`); colours come back
    as float32 RGBA (the wire type), points as float64, plus ``frame_id`` and ``stamp_ns``."""
    from visualization_msgs.msg import Marker, MarkerArray

    _check_type(msg, MarkerArray)
    out = []
    for i, m in enumerate(msg.markers):
        if frame_id is not None and m.header.frame_id != frame_id:
            raise ContractError(f"markers[{i}].header.frame_id", m.header.frame_id, f"expected {frame_id!r}")
        if m.action == Marker.DELETEALL:
            continue
        if m.action != Marker.ADD:
            raise ContractError(f"markers[{i}].action", m.action, "expected ADD or DELETEALL")
        kind = _MARKER_NAMES.get(m.type)
        if kind is None:
            raise ContractError(f"markers[{i}].type", m.type, f"not one of {sorted(_MARKER_NAMES)}")
        pts = np.array([(p.x, p.y, p.z) for p in m.points], dtype=np.float64).reshape(-1, 3)
        _finite(f"markers[{i}].points", pts)
        cols = np.array([(c.r, c.g, c.b, c.a) for c in m.colors], dtype=np.float32).reshape(-1, 4)
        if len(cols) and len(cols) != len(pts):
            raise ContractError(f"markers[{i}].colors", len(cols), f"expected 0 or {len(pts)} colours")
        if kind in _LIST_TYPES and not len(pts):
            raise ContractError(f"markers[{i}].points", 0, f"a {kind} marker needs points")
        spec: dict[str, Any] = {
            "ns": m.ns, "id": int(m.id), "type": kind, "frame_id": m.header.frame_id,
            "stamp_ns": stamp_to_ns(m.header.stamp),
            "position": np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z]),
            "scale": np.array([m.scale.x, m.scale.y, m.scale.z]),
            "color": np.array([m.color.r, m.color.g, m.color.b, m.color.a], dtype=np.float32),
        }
        if len(pts):
            spec["points"] = pts
        if len(cols):
            spec["colors"] = cols
        if kind == "text":
            spec["text"] = m.text
        out.append(spec)
    return out


def _pack_rgb(rgb: np.ndarray) -> np.ndarray:
    """(n, 3) colours in [0, 1] -> float32 whose bits are 0x00RRGGBB (the PCL / RViz / Foxglove "rgb")."""
    q = np.rint(rgb * 255.0).astype(np.uint32)
    return ((q[:, 0] << 16) | (q[:, 1] << 8) | q[:, 2]).view(np.float32)


def encode_point_cloud(xyz: Any, rgb: Any, frame_id: str, stamp_ns: int) -> Any:
    """PointCloud2 of n points: float32 x, y, z and a packed "rgb" (8 bits per channel), one row."""
    from sensor_msgs.msg import PointCloud2, PointField

    pts = _as_f32("points", xyz, 2)
    if pts.shape[1] != 3:
        raise ContractError("points", pts.shape, "expected (n, 3)")
    cols = _rgba("colors", rgb, pts.shape[0])[:, :3] if np.ndim(rgb) == 2 else None
    if cols is None:
        raise ContractError("colors", np.shape(rgb), f"expected {pts.shape[0]} x 3 colours")
    rec = np.empty(pts.shape[0], dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgb", "<f4")])
    rec["x"], rec["y"], rec["z"] = pts[:, 0], pts[:, 1], pts[:, 2]
    rec["rgb"] = _pack_rgb(cols)
    msg = PointCloud2()
    msg.header.stamp, msg.header.frame_id = stamp_from_ns(stamp_ns), frame_id
    msg.height, msg.width = 1, pts.shape[0]
    msg.fields = [PointField(name=n, offset=o, datatype=PointField.FLOAT32, count=1) for n, o in CLOUD_FIELDS]
    msg.is_bigendian = False
    msg.point_step = CLOUD_POINT_STEP
    msg.row_step = CLOUD_POINT_STEP * pts.shape[0]
    msg.data = array.array("B", rec.tobytes())
    msg.is_dense = True
    return msg


def decode_point_cloud(msg: Any) -> tuple[np.ndarray, np.ndarray]:
    """(xyz float32 (n, 3), rgb float32 (n, 3) in [0, 1], 8-bit steps) of an :func:`encode_point_cloud` cloud."""
    from sensor_msgs.msg import PointCloud2, PointField

    _check_type(msg, PointCloud2)
    got = [(f.name, int(f.offset), int(f.datatype), int(f.count)) for f in msg.fields]
    want = [(n, o, PointField.FLOAT32, 1) for n, o in CLOUD_FIELDS]
    if got != want:
        raise ContractError("fields", got, f"expected {want}")
    if msg.is_bigendian:
        raise ContractError("is_bigendian", msg.is_bigendian, "expected false")
    if msg.point_step != CLOUD_POINT_STEP:
        raise ContractError("point_step", msg.point_step, f"expected {CLOUD_POINT_STEP}")
    n = int(msg.height) * int(msg.width)
    if n == 0:
        raise ContractError("height x width", (msg.height, msg.width), "empty cloud")
    if msg.row_step != CLOUD_POINT_STEP * msg.width:
        raise ContractError("row_step", msg.row_step, f"expected {CLOUD_POINT_STEP * msg.width}")
    raw = bytes(msg.data)
    if len(raw) != CLOUD_POINT_STEP * n:
        raise ContractError("data", f"{len(raw)} bytes", f"expected {CLOUD_POINT_STEP * n}")
    rec = np.frombuffer(raw, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgb", "<u4")])
    xyz = np.stack([rec["x"], rec["y"], rec["z"]], axis=1).astype(np.float32)
    _finite("data", xyz)
    q = rec["rgb"]
    rgb = np.stack([(q >> 16) & 255, (q >> 8) & 255, q & 255], axis=1).astype(np.float32) / 255.0
    return xyz, rgb
