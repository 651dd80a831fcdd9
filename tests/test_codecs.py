"""Codecs round-trip exactly and reject malformed messages with ContractError."""
import array
import copy
import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from sensor_msgs.msg import Image, JointState, LaserScan
from std_msgs.msg import Float32MultiArray, MultiArrayDimension, String

from sm_msgs_py import ContractError, codecs

FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
f32 = hnp.from_dtype(np.dtype(np.float32), allow_nan=False, allow_infinity=False)


def matrices(rows=st.integers(1, 40), cols=st.integers(1, 12)):
    return st.tuples(rows, cols).flatmap(lambda rc: hnp.arrays(np.float32, rc, elements=f32))


# ------------------------------------------------------------------ round trips
@FAST
@given(st.integers(1, 30), st.integers(1, 6), st.integers(1, 50), st.data())
def test_transitions_round_trip_bit_exact(n, n_m, n_s, data):
    arrs = [data.draw(hnp.arrays(np.float32, (n, w), elements=f32)) for w in (n_m, n_s, n_m, n_s)]
    t = codecs.decode_transitions(codecs.encode_transitions(*arrs), n_m, n_s)
    for name, a in zip(codecs.TRANSITION_BLOCKS, arrs):
        assert getattr(t, name).tobytes() == a.tobytes()
    assert len(t) == n


@FAST
@given(matrices())
def test_matrix_round_trip_bit_exact(m):
    back = codecs.decode_matrix(codecs.encode_matrix(m, "probe", "encoding"), "probe", "encoding", m.shape[1])
    assert back.dtype == np.float32 and back.shape == m.shape and back.tobytes() == m.tobytes()


@FAST
@given(hnp.arrays(np.float64, st.integers(1, 8), elements=st.floats(-1e6, 1e6)))
def test_motor_state_round_trip_exact(pos):
    names = [f"j{i}" for i in range(pos.size)]
    back = codecs.decode_motor_state(codecs.encode_motor_state(pos, names, 42), names)
    assert back.tobytes() == pos.tobytes()


@FAST
@given(st.sampled_from(["distance", "rgb", "abstract"]), st.integers(1, 20), st.data())
def test_sensation_round_trip_bit_exact(kind, k, data):
    size = 3 * k if kind == "rgb" else k
    v = data.draw(hnp.arrays(np.float32, size, elements=f32))
    msg = codecs.encode_sensation(v, kind, stamp_ns=123)
    expected_type = {"distance": LaserScan, "rgb": Image, "abstract": Float32MultiArray}[kind]
    assert isinstance(msg, expected_type)
    assert codecs.decode_sensation(msg, size).tobytes() == v.tobytes()


@FAST
@given(st.dictionaries(st.text(min_size=1, max_size=10), st.one_of(
    st.floats(allow_nan=False, allow_infinity=False), st.integers(-10**12, 10**12)), min_size=1, max_size=8))
def test_metrics_round_trip_exact(values):
    back = codecs.decode_metrics(codecs.encode_metrics(values, "sm_evaluator"), "sm_evaluator")
    assert back == {k: float(v) for k, v in values.items()}


def test_world_description_round_trip():
    d = dict(world="arm", seed=7, exploration="MMT", joint_names=["joint1", "joint2", "joint3"],
             motor_low=[-math.pi] * 3, motor_high=[math.pi] * 3, sensation_kind="distance", sensation_size=10,
             parameters={"n_rays": 10})
    desc = codecs.decode_world_description(codecs.encode_world_description(d))
    assert desc.to_dict() == {**d, "version": codecs.WORLD_DESCRIPTION_VERSION}
    assert desc.motor_low == tuple([-math.pi] * 3)


def test_stamps_round_trip():
    assert codecs.stamp_to_ns(codecs.stamp_from_ns(12_345_678_901)) == 12_345_678_901
    js = codecs.encode_motor_state([0.0], ["a"], stamp_ns=5_000_000_123)
    assert codecs.stamp_to_ns(js.header.stamp) == 5_000_000_123


# ------------------------------------------------------------------ named errors
def good_transitions(n=4):
    rng = np.random.default_rng(0)
    return codecs.encode_transitions(*(rng.standard_normal((n, w)).astype(np.float32) for w in (3, 4, 3, 4)))


@pytest.mark.parametrize("mutate, field", [
    (lambda m: setattr(m.layout.dim[1], "label", "motor"), "layout.dim.label"),
    (lambda m: m.layout.dim.pop(), "layout.dim.label"),
    (lambda m: setattr(m.layout.dim[0], "stride", 1), "layout.dim[transition].stride"),
    (lambda m: setattr(m.layout, "data_offset", 2), "layout.data_offset"),
    (lambda m: setattr(m, "data", array.array("f", list(m.data)[:-1])), "data"),
    (lambda m: setattr(m, "data", array.array("f", list(m.data) + [0.0])), "data"),
    (lambda m: m.data.__setitem__(14 + 8, float("nan")), "m_t1"),
    (lambda m: m.data.__setitem__(0, float("inf")), "m_t"),
    (lambda m: setattr(m.layout.dim[0], "size", 0), "layout.dim[transition].size"),
], ids=["label", "missing-dim", "stride", "offset", "short", "long", "nan", "inf", "empty"])
def test_transition_decoder_names_the_field(mutate, field):
    msg = good_transitions()
    mutate(msg)
    with pytest.raises(ContractError) as info:
        codecs.decode_transitions(msg)
    assert info.value.field == field
    assert field in str(info.value)


def test_transition_decoder_checks_expected_and_consistent_dims():
    with pytest.raises(ContractError, match=r"layout.dim\[m_t\].size=3"):
        codecs.decode_transitions(good_transitions(), motor_dim=2)
    msg = good_transitions()
    # Make m_t1 wider than m_t while keeping the layout self-consistent.
    msg.layout.dim[3].size = msg.layout.dim[3].stride = 4
    msg.layout.dim[4].size = msg.layout.dim[4].stride = 3
    with pytest.raises(ContractError, match="m_t1"):
        codecs.decode_transitions(msg)


def test_encoders_reject_bad_input():
    with pytest.raises(ContractError, match="m_t1"):
        codecs.encode_transitions(np.zeros((3, 3)), np.zeros((3, 4)), np.zeros((2, 3)), np.zeros((3, 4)))
    with pytest.raises(ContractError, match="non-finite"):
        codecs.encode_matrix(np.array([[1.0, np.nan]]), "probe", "motor")
    with pytest.raises(ContractError, match="empty"):
        codecs.encode_matrix(np.zeros((0, 3)), "probe", "motor")
    with pytest.raises(ContractError, match="name"):
        codecs.encode_motor_state([1.0, 2.0], ["a"])
    with pytest.raises(ContractError, match="sensation_kind"):
        codecs.encode_sensation([1.0], "sonar")


def test_motor_state_decoder_rejections():
    names = ["joint1", "joint2", "joint3"]
    good = codecs.encode_motor_state([0.1, 0.2, 0.3], names)
    with pytest.raises(ContractError, match=r"^name=\['joint1', 'joint3', 'joint2'\]"):
        codecs.decode_motor_state(codecs.encode_motor_state([0.1, 0.2, 0.3], ["joint1", "joint3", "joint2"]), names)
    with pytest.raises(ContractError, match="position"):
        codecs.decode_motor_state(JointState(name=names, position=[0.1, 0.2]), names)
    with pytest.raises(ContractError, match="position"):
        codecs.decode_motor_state(JointState(name=names, position=[0.1, float("nan"), 0.2]), names)
    with pytest.raises(ContractError, match="empty"):
        codecs.decode_motor_state(JointState(), names)
    with pytest.raises(ContractError, match=r"position\[joint2\]=5.0: outside"):
        codecs.decode_motor_state(codecs.encode_motor_state([0.0, 5.0, 0.0], names), names, -math.pi, math.pi)
    assert codecs.decode_motor_state(good, names, -math.pi, math.pi).tolist() == [0.1, 0.2, 0.3]


def test_sensation_decoder_rejections():
    with pytest.raises(ContractError, match="ranges"):
        codecs.decode_sensation(codecs.encode_sensation(np.ones(10, np.float32), "distance"), 9)
    scan = codecs.encode_sensation(np.ones(10, np.float32), "distance")
    scan.ranges[3] = float("inf")
    with pytest.raises(ContractError, match="non-finite"):
        codecs.decode_sensation(scan)
    img = codecs.encode_sensation(np.ones(48, np.float32), "rgb")
    img.encoding = "rgb8"
    with pytest.raises(ContractError, match="encoding='rgb8'"):
        codecs.decode_sensation(img)
    img = codecs.encode_sensation(np.ones(48, np.float32), "rgb")
    img.data = array.array("B", bytes(img.data)[:-4])
    with pytest.raises(ContractError, match="data"):
        codecs.decode_sensation(img)
    with pytest.raises(ContractError, match="msg"):
        codecs.decode_sensation(String(data="x"))


def test_world_description_rejections():
    base = dict(world="discrete", joint_names=["m1", "m2", "m3"], motor_low=[0, 0, 0], motor_high=[16, 16, 4],
                sensation_kind="abstract", sensation_size=4)
    cases = {
        "joint_names": {**base, "joint_names": ["m1", "m1", "m3"]},
        "motor_low": {**base, "motor_low": [0, 0]},
        "motor_high[m2]": {**base, "motor_high": [16, 0, 4]},
        "sensation_kind": {**base, "sensation_kind": "smell"},
        "sensation_size": {**base, "sensation_size": 0},
    }
    for field, d in cases.items():
        with pytest.raises(ContractError) as info:
            codecs.WorldDescription.from_dict(d)
        assert info.value.field == field
    with pytest.raises(ContractError, match="not JSON"):
        codecs.decode_world_description(String(data="{oops"))
    with pytest.raises(ContractError, match="motor_low.*missing"):
        codecs.decode_world_description(String(data='{"world": "x"}'.replace('"world": "x"', '"world": "x", '
                                                                             '"joint_names": ["a"]')))


def test_metrics_decoder_rejections():
    msg = codecs.encode_metrics({"Q_p": 0.5}, "sm_evaluator")
    msg.status[0].values[0].value = "high"
    with pytest.raises(ContractError, match=r"values\[Q_p\]='high'"):
        codecs.decode_metrics(msg)
    with pytest.raises(ContractError, match="status.name"):
        codecs.decode_metrics(codecs.encode_metrics({"a": 1}, "x"), "y")
    with pytest.raises(ContractError, match="missing"):
        codecs.decode_metrics(codecs.encode_metrics({"a": 1}, "x"), required=["Q_h"])


# ------------------------------------------------------------------ property: random garbage
labels = st.sampled_from(["transition", "m_t", "s_t", "m_t1", "s_t1", "probe", "motor", "", "x"])
dims = st.builds(lambda l, s, r: MultiArrayDimension(label=l, size=s, stride=r), labels, st.integers(0, 12),
                 st.integers(0, 200))
values = st.floats(width=32, allow_nan=True, allow_infinity=True)


@FAST
@given(st.lists(dims, max_size=6), st.integers(0, 3), st.lists(values, max_size=150))
def test_random_multiarrays_decode_consistently_or_raise_contract_error(dim_list, offset, data):
    msg = Float32MultiArray()
    msg.layout.dim = dim_list
    msg.layout.data_offset = offset
    msg.data = array.array("f", data)
    for decode in (lambda m: codecs.decode_transitions(m), lambda m: codecs.decode_matrix(m, "probe", "motor"),
                   lambda m: codecs.decode_sensation(m), lambda m: codecs.decode_translations(m)):
        try:
            out = decode(msg)
        except ContractError:
            continue
        # Accepted: then it must be exactly what the layout says, all finite, nothing dropped.
        arrays = [out] if isinstance(out, np.ndarray) else (list(out) if isinstance(out, tuple) else
                                                            [getattr(out, n) for n in codecs.TRANSITION_BLOCKS])
        assert sum(a.size for a in arrays) == len(data)
        assert all(np.isfinite(a).all() for a in arrays)


@FAST
@given(st.lists(st.text(max_size=6), max_size=5), st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=5))
def test_random_joint_states_decode_or_raise_contract_error(names, positions):
    msg = JointState(name=names, position=positions)
    expected = ["joint1", "joint2", "joint3"]
    try:
        out = codecs.decode_motor_state(msg, expected, -math.pi, math.pi)
    except ContractError:
        return
    assert names == expected and out.tolist() == positions and np.all(np.abs(out) <= math.pi)


@FAST
@given(st.integers(0, 3), st.integers(0, 20), st.sampled_from(["32FC3", "rgb8", ""]), st.integers(0, 300),
       st.binary(max_size=300))
def test_random_images_decode_or_raise_contract_error(height, width, encoding, step, data):
    msg = Image(height=height, width=width, encoding=encoding, step=step, data=data)
    try:
        out = codecs.decode_sensation(msg)
    except ContractError:
        return
    assert out.size == 3 * width and height == 1 and len(data) == 12 * width and np.isfinite(out).all()


@FAST
@given(st.text(max_size=200))
def test_random_strings_decode_or_raise_contract_error(text):
    try:
        desc = codecs.decode_world_description(String(data=text))
    except ContractError:
        return
    assert len(desc.joint_names) == len(desc.motor_low)


@FAST
@given(st.lists(st.tuples(st.text(max_size=5), st.text(max_size=8)), max_size=5))
def test_random_diagnostics_decode_or_raise_contract_error(pairs):
    msg = codecs.encode_metrics({"a": 1.0}, "n")
    msg.status[0].values = [copy.copy(msg.status[0].values[0]) for _ in pairs]
    for kv, (k, v) in zip(msg.status[0].values, pairs):
        kv.key, kv.value = k, v
    try:
        out = codecs.decode_metrics(msg)
    except ContractError:
        return
    assert set(out) == {k for k, _ in pairs}
    assert isinstance(msg, DiagnosticArray)


# ------------------------------------------------------------------ property: valid messages, one field broken
MUTATIONS = ("label", "size", "stride", "offset", "drop", "extra", "nan", "inf", "rows")


def mutate_layout(msg: Float32MultiArray, how: str, where: int, value_index: int) -> None:
    dims = msg.layout.dim
    d = dims[where % len(dims)]
    if how == "label":
        d.label = d.label + "_"
    elif how == "size":
        d.size += 1
    elif how == "stride":
        d.stride += 1
    elif how == "offset":
        msg.layout.data_offset = 1
    elif how == "drop":
        msg.data = array.array("f", list(msg.data)[:-1])
    elif how == "extra":
        msg.data = array.array("f", list(msg.data) + [0.0])
    elif how in ("nan", "inf"):
        msg.data[value_index % len(msg.data)] = float(how)
    elif how == "rows":
        dims[0].size += 1
        dims[0].stride = dims[0].size * sum(x.size for x in dims[1:])


@FAST
@given(st.integers(1, 12), st.integers(1, 4), st.integers(1, 10), st.sampled_from(MUTATIONS),
       st.integers(0, 10), st.integers(0, 10**6))
def test_one_broken_field_of_a_valid_batch_is_always_rejected(n, n_m, n_s, how, where, value_index):
    rng = np.random.default_rng(n * 31 + n_m)
    arrs = [rng.standard_normal((n, w)).astype(np.float32) for w in (n_m, n_s, n_m, n_s)]
    msg = codecs.encode_transitions(*arrs)
    assert len(codecs.decode_transitions(msg, n_m, n_s)) == n       # valid before the mutation
    mutate_layout(msg, how, where, value_index)
    with pytest.raises(ContractError):
        codecs.decode_transitions(msg, n_m, n_s)


@FAST
@given(st.integers(1, 20), st.integers(1, 5), st.sampled_from(MUTATIONS), st.integers(0, 10), st.integers(0, 10**6),
       st.sampled_from(["matrix", "translations", "abstract"]))
def test_one_broken_field_of_every_labelled_array_is_rejected(n, d, how, where, value_index, kind):
    rng = np.random.default_rng(n + 7 * d)
    if kind == "matrix":
        msg = codecs.encode_matrix(rng.standard_normal((n, d)).astype(np.float32), "probe", "encoding")
        decode = lambda m: codecs.decode_matrix(m, "probe", "encoding", d)  # noqa: E731
    elif kind == "translations":
        msg = codecs.encode_translations(rng.standard_normal((n, 2)), rng.standard_normal((n, 2)))
        decode = codecs.decode_translations
    else:
        msg = codecs.encode_sensation(rng.standard_normal(d).astype(np.float32), "abstract")
        decode = lambda m: codecs.decode_sensation(m, d)  # noqa: E731
    decode(msg)
    mutate_layout(msg, how, where, value_index)
    with pytest.raises(ContractError):
        decode(msg)


json_values = st.recursive(st.none() | st.booleans() | st.integers(-10**400, 10**400) | st.floats() | st.text(max_size=5),
                           lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=5), inner, max_size=4),
                           max_leaves=12)


@FAST
@given(st.fixed_dictionaries({}, optional={
    "world": json_values | st.sampled_from(["arm", "discrete"]),
    "joint_names": json_values | st.just(["a", "b"]),
    "motor_low": json_values | st.just([0, 0]),
    "motor_high": json_values | st.just([1, 2]),
    "sensation_kind": json_values | st.sampled_from(["distance", "rgb", "abstract"]),
    "sensation_size": json_values | st.integers(-3, 60),
    "seed": json_values, "parameters": json_values}))
def test_random_world_descriptions_decode_or_raise_contract_error(d):
    import json as _json
    try:
        text = _json.dumps(d)
    except (ValueError, OverflowError):
        return
    try:
        desc = codecs.decode_world_description(String(data=text))
    except ContractError:
        return
    assert len(desc.joint_names) == len(desc.motor_low) == len(desc.motor_high)
    assert all(lo < hi for lo, hi in zip(desc.motor_low, desc.motor_high))
    assert desc.sensation_size > 0 and desc.sensation_kind in codecs.SENSATION_KINDS
