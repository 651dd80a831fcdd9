"""The fast CDR readers (:func:`sm_msgs_py.cdr.read`) give what rclpy's deserializer gives, for any
message of their four types, as DDS (our canonical serializer) and as another writer (rosbags)
lay the bytes out; a truncated payload is a ValueError, never a wrong value."""
from __future__ import annotations

import array

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

rclpy = pytest.importorskip("rclpy")
from geometry_msgs.msg import PointStamped  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from sensor_msgs.msg import Image, JointState, LaserScan  # noqa: E402

from sm_msgs_py import cdr  # noqa: E402

names = st.lists(st.text(st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=6), max_size=5)
doubles = st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), max_size=6)
floats = st.lists(st.floats(allow_nan=True, allow_infinity=True, width=32), max_size=12)
sec = st.integers(-2**31, 2**31 - 1)
nanosec = st.integers(0, 999_999_999)
frame = st.text(max_size=9)
SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def same(a, b) -> bool:
    return np.array_equal(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64), equal_nan=True)


def header(msg, s, ns, f):
    msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = s, ns, f
    return msg


@SETTINGS
@given(sec, nanosec, frame, names, doubles, doubles, doubles)
def test_joint_state_reads_as_rclpy_reads_it(s, ns, f, name, position, velocity, effort):
    msg = header(JointState(name=name, position=array.array("d", position), velocity=array.array("d", velocity),
                            effort=array.array("d", effort)), s, ns, f)
    raw = cdr.serialize(msg)
    got, ref = cdr.read(raw, "sensor_msgs/msg/JointState"), deserialize_message(raw, JointState)
    assert got.stamp_ns == s * 10**9 + ns and got.frame_id == ref.header.frame_id and got.name == list(ref.name)
    assert same(got.position, ref.position) and same(got.velocity, ref.velocity) and same(got.effort, ref.effort)


@SETTINGS
@given(st.lists(st.sampled_from([["j1", "j2"], ["j1", "j2", "j3"], ["j1", "j2x"], ["j1"], [], ["j1", "j2"]]),
                min_size=2, max_size=8), st.lists(frame, min_size=8, max_size=8))
def test_a_stream_of_joint_states_reads_each_names_as_rclpy_does(sequence, frames):
    """The reader keeps the last message's names to compare the next one's bytes with: names that
    repeat, change, share a prefix or move (another frame id) each still read as rclpy reads them,
    and a caller changing its list does not change the next message's."""
    for names_, f in zip(sequence, frames):
        raw = cdr.serialize(header(JointState(name=names_, position=array.array("d", [0.5] * len(names_))), 1, 2, f))
        got = cdr.read(raw, "sensor_msgs/msg/JointState")
        assert got.name == list(deserialize_message(raw, JointState).name)
        got.name.append("changed by the caller")


@SETTINGS
@given(sec, nanosec, frame, st.lists(st.floats(width=32), min_size=7, max_size=7), floats, floats)
def test_laser_scan_reads_as_rclpy_reads_it(s, ns, f, seven, ranges, intensities):
    msg = header(LaserScan(ranges=array.array("f", ranges), intensities=array.array("f", intensities)), s, ns, f)
    (msg.angle_min, msg.angle_max, msg.angle_increment, msg.time_increment, msg.scan_time, msg.range_min,
     msg.range_max) = seven
    raw = cdr.serialize(msg)
    got, ref = cdr.read(raw, "sensor_msgs/msg/LaserScan"), deserialize_message(raw, LaserScan)
    assert got.stamp_ns == s * 10**9 + ns and got.frame_id == ref.header.frame_id
    assert same([got.angle_min, got.angle_max, got.angle_increment, got.time_increment, got.scan_time,
                 got.range_min, got.range_max], [ref.angle_min, ref.angle_max, ref.angle_increment,
                                                 ref.time_increment, ref.scan_time, ref.range_min, ref.range_max])
    assert got.ranges.dtype == np.float32 and same(got.ranges, ref.ranges) and same(got.intensities, ref.intensities)


@SETTINGS
@given(sec, nanosec, frame, st.integers(0, 9), st.integers(0, 9), st.sampled_from(["rgb8", "mono8", "32FC3", ""]),
       st.integers(0, 1), st.binary(max_size=40))
def test_image_reads_as_rclpy_reads_it(s, ns, f, h, w, encoding, big, data):
    msg = header(Image(height=h, width=w, encoding=encoding, is_bigendian=big, step=3 * w, data=data), s, ns, f)
    raw = cdr.serialize(msg)
    got, ref = cdr.read(raw, "sensor_msgs/msg/Image"), deserialize_message(raw, Image)
    assert (got.stamp_ns, got.frame_id, got.height, got.width, got.encoding, got.is_bigendian, got.step) == (
        s * 10**9 + ns, ref.header.frame_id, ref.height, ref.width, ref.encoding, ref.is_bigendian, ref.step)
    assert got.data.tobytes() == bytes(ref.data)


@SETTINGS
@given(sec, nanosec, frame, st.lists(st.floats(width=64), min_size=3, max_size=3))
def test_point_stamped_reads_as_rclpy_reads_it(s, ns, f, xyz):
    msg = header(PointStamped(), s, ns, f)
    msg.point.x, msg.point.y, msg.point.z = xyz
    raw = cdr.serialize(msg)
    got, ref = cdr.read(raw, "geometry_msgs/msg/PointStamped"), deserialize_message(raw, PointStamped)
    assert got.stamp_ns == s * 10**9 + ns and got.frame_id == ref.header.frame_id
    assert same([got.x, got.y, got.z], [ref.point.x, ref.point.y, ref.point.z])


def test_bytes_laid_out_by_another_writer_read_the_same():
    """rosbags' serializer (not ours): an odd-length frame_id and names move every later field's alignment."""
    ts = pytest.importorskip("rosbags.typesys").get_typestore(pytest.importorskip("rosbags.typesys").Stores.ROS2_JAZZY)
    T = ts.types
    hdr = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=7, nanosec=5), frame_id="abc")
    js = T["sensor_msgs/msg/JointState"](header=hdr, name=["a", "bcde", "fg"], position=np.array([1.0, 2.0, np.nan]),
                                         velocity=np.zeros(0), effort=np.array([3.5]))
    got = cdr.read(ts.serialize_cdr(js, "sensor_msgs/msg/JointState"), "sensor_msgs/msg/JointState")
    assert got.stamp_ns == 7 * 10**9 + 5 and got.name == ["a", "bcde", "fg"] and got.velocity.size == 0
    assert same(got.position, [1.0, 2.0, np.nan]) and same(got.effort, [3.5])
    scan = T["sensor_msgs/msg/LaserScan"](header=hdr, angle_min=0.5, angle_max=1.0, angle_increment=0.25,
                                          time_increment=0.0, scan_time=0.1, range_min=0.05, range_max=8.0,
                                          ranges=np.array([1.0, np.inf], np.float32), intensities=np.zeros(0, np.float32))
    got = cdr.read(ts.serialize_cdr(scan, "sensor_msgs/msg/LaserScan"), "sensor_msgs/msg/LaserScan")
    assert same(got.ranges, [1.0, np.inf]) and got.range_min == np.float32(0.05) and got.range_max == 8.0


def test_another_type_or_encoding_is_left_to_rclpy_and_a_short_payload_is_an_error():
    msg = JointState(name=["j1"], position=array.array("d", [1.0]))
    raw = cdr.serialize(msg)
    assert cdr.read(raw, "sensor_msgs/msg/Imu") is None
    assert cdr.read(b"\x00\x00" + raw[2:], "sensor_msgs/msg/JointState") is None     # big endian
    for cut in (3, 10, 20, len(raw) - 9):
        with pytest.raises(ValueError):
            cdr.read(raw[:cut], "sensor_msgs/msg/JointState")


def _fields(v):
    """A read value as comparable plain data (arrays by their bytes, so NaN and -0.0 count)."""
    if isinstance(v, ValueError):
        return ("error", str(v))
    return tuple(np.asarray(x).tobytes() if isinstance(x, (np.ndarray, float)) else x for x in v)


@SETTINGS
@given(st.lists(st.tuples(st.sampled_from([["j1", "j2"], ["j1", "j2", "j3"], ["j2", "j1"]]), sec, nanosec,
                          st.sampled_from(["", "base"]), st.lists(st.floats(width=64), min_size=3, max_size=3),
                          st.sampled_from([0, 2, 3]), st.integers(0, 40)), min_size=1, max_size=40))
def test_many_joint_states_read_at_once_read_as_each_alone(rows):
    """cdr_batch.read_many (the offline pairing's reader): payloads that share a layout are read as
    rows of one matrix; the values equal cdr.read's payload by payload, with names, frames and
    sequence lengths changing, a truncated payload's ValueError in its place."""
    from sm_msgs_py.cdr_batch import read_many
    raws = []
    for names_, s, ns, f, pos, nvel, cut in rows:
        raw = cdr.serialize(header(JointState(name=names_, position=array.array("d", pos[:len(names_)]),
                                              velocity=array.array("d", pos[:nvel])), s, ns, f))
        raws.append(raw[:-cut] if cut and cut < 8 else raw)
    raws += [raws[0]] * 9                       # a group of one layout, read at once
    got = read_many(raws, "sensor_msgs/msg/JointState")

    def alone(r):
        try:
            return cdr.read(r, "sensor_msgs/msg/JointState")
        except ValueError as exc:
            return exc
    assert [_fields(v) for v in got] == [_fields(alone(r)) for r in raws]


@SETTINGS
@given(st.lists(st.tuples(sec, nanosec, st.lists(st.floats(width=32), min_size=7, max_size=7),
                          st.integers(8, 10), st.sampled_from([0, 10])), min_size=8, max_size=30))
def test_many_scans_read_at_once_read_as_each_alone(rows):
    from sm_msgs_py.cdr_batch import read_many
    raws = []
    for s, ns, seven, n, ni in rows:
        msg = header(LaserScan(ranges=array.array("f", [float(x) for x in range(n)]),
                               intensities=array.array("f", [0.5] * ni)), s, ns, "laser")
        (msg.angle_min, msg.angle_max, msg.angle_increment, msg.time_increment, msg.scan_time, msg.range_min,
         msg.range_max) = seven
        raws.append(cdr.serialize(msg))
    got = read_many(raws, "sensor_msgs/msg/LaserScan")
    assert [_fields(v) for v in got] == [_fields(cdr.read(r, "sensor_msgs/msg/LaserScan")) for r in raws]


def test_a_block_decodes_as_each_message_alone_big_endian_included():
    """The offline pairing's block decoding (robot_io.decode_raw_many) gives what decode_raw gives
    each message: a big-endian payload (another writer's choice) goes to rclpy, not lost as None."""
    rosbags = pytest.importorskip("rosbags.typesys")
    from sm_sim.ros import robot_io
    ts = rosbags.get_typestore(rosbags.Stores.ROS2_JAZZY)
    T = ts.types
    msg = T["sensor_msgs/msg/JointState"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=3, nanosec=4), frame_id="f"),
        name=["j1", "j2"], position=np.array([0.5, -0.5]), velocity=np.zeros(0), effort=np.zeros(0))
    little = ts.serialize_cdr(msg, "sensor_msgs/msg/JointState")
    big = ts.serialize_cdr(msg, "sensor_msgs/msg/JointState", little_endian=False)
    raws = [bytes(little)] * 9 + [bytes(big), bytes(little)[:20]]
    got = robot_io.decode_raw_many(raws, "sensor_msgs/msg/JointState")
    for raw, v in zip(raws[:10], got):
        ref = robot_io.decode_raw(raw, "sensor_msgs/msg/JointState")
        assert list(v.name) == list(ref.name) == ["j1", "j2"] and same(v.position, ref.position)
    assert isinstance(got[-1], robot_io.ContractError) and "not a sensor_msgs/msg/JointState" in str(got[-1])
