"""World behaviour: discrete lattice, validity, determinism, bad parameters."""
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from sm_sim import REGIMES, Exploration, SimConfigError, make_world


def test_discrete_probe_grid_redundancy():
    w = make_world("discrete", 3)
    m, p = w.probe_grid()
    assert m.shape == (125, 3) and p.shape == (125, 2)
    assert set(np.unique(m[:, 0])) == {0.0, 1.0, 4.0, 9.0, 16.0}
    assert set(np.unique(m[:, 2])) == {0.0, 1.0, 2.0, 3.0, 4.0}
    assert w.motor_values() == [[0, 1, 4, 9, 16], [0, 1, 4, 9, 16], [0, 1, 2, 3, 4]]
    grid = p.reshape(5, 5, 5, 2)
    # every m3 maps to the same p ...
    assert np.all(grid == grid[:, :, :1, :])
    # ... and p = sqrt(m1), sqrt(m2) on the integer 5x5 window
    np.testing.assert_array_equal(grid[:, :, 0, 0], np.repeat(np.arange(5.0)[:, None], 5, axis=1))
    # the sensation ignores m3 too, at any translation
    t = np.array([[7.0, 2.0]])
    s, v = w.sense(m, np.repeat(t, len(m), axis=0))
    assert v.all()
    s = s.reshape(5, 5, 5, 4)
    assert np.all(s == s[:, :, :1, :])


def test_discrete_torus_lookup_and_channels():
    w = make_world("discrete", 4)
    assert w.table.shape == (10, 10, 4)
    # channels O(1): standardised over the grid
    np.testing.assert_allclose(w.table.std(axis=(0, 1)), 1.0, rtol=1e-5)
    m = np.array([[16.0, 9.0, 0.0]])                 # p = (4, 3)
    s, _ = w.sense(m, np.array([[8.0, 9.0]]))        # cell (12 % 10, 12 % 10) = (2, 2)
    np.testing.assert_array_equal(s[0], w.table[2, 2])
    # channels are cubic polynomials of the cell coordinates: 4th finite differences vanish
    x = np.arange(10.0)
    for c in range(4):
        col = w.table[:, 5, c].astype(np.float64)
        assert np.max(np.abs(np.diff(col, 4))) < 1e-4
        assert np.max(np.abs(np.diff(col, 3))) > 1e-6 or np.max(np.abs(np.diff(w.table[5, :, c], 3))) > 1e-6


def test_discrete_off_lattice_rounds_and_out_of_range_rejected():
    w = make_world("discrete", 0)
    np.testing.assert_array_equal(w.sensor_position(np.array([[2.0, 5.0, 1.5]])), [[1.0, 2.0]])
    with pytest.raises(SimConfigError, match="motor"):
        w.sense(np.array([[17.0, 0.0, 0.0]]), np.zeros((1, 2)))
    with pytest.raises(SimConfigError, match="motor"):
        w.sense(np.array([[-1.0, 0.0, 0.0]]), np.zeros((1, 2)))


def test_discrete_sampling_uniform_over_lattice():
    w = make_world("discrete", 0)
    m = w.sample_motor(np.random.default_rng(0), 50000)
    vals, counts = np.unique(m[:, 0], return_counts=True)
    assert vals.tolist() == [0.0, 1.0, 4.0, 9.0, 16.0]
    assert np.all(np.abs(counts / 50000 - 0.2) < 0.01)
    t = w.sample_translation(np.random.default_rng(1), 10000)
    assert set(np.unique(t).tolist()) == set(range(10))


def test_arm_kinematics():
    w = make_world("arm", 0)
    m = np.array([[0.0, 0.0, 0.0], [math.pi / 2, -math.pi / 2, 0.0], [0.0, math.pi, 0.0]])
    np.testing.assert_allclose(w.sensor_position(m), [[3, 0], [2, 1], [-1, 0]], atol=1e-12)
    m, p = w.probe_grid()
    assert m.shape == (512, 3) and p.shape == (512, 2)
    assert m.min() == -math.pi and m.max() < math.pi
    assert np.all(np.linalg.norm(p, axis=1) <= 3 + 1e-12)


def test_arm_objects_keep_the_reach_disk_clear():
    """By default no object intersects the disk the tip reaches at the initial position (the arm is
    not built inside an object), so MM, which never moves the room, can visit every probe state."""
    for seed in range(25):
        w = make_world("arm", seed)
        assert w.clear_reach and w.objects
        for o in w.objects:
            assert math.hypot(*o["center"]) > 3 + o["size"], (seed, o)
        g, _ = w.probe_grid()
        assert w.sense(g, np.zeros((len(g), 2)))[1].all()
    assert make_world("arm", 7).objects == make_world("arm", 7).objects
    cluttered = make_world("arm", 1, clear_reach=False)       # seed 1's objects cover ~21 % of the disk
    g, _ = cluttered.probe_grid()
    assert not cluttered.sense(g, np.zeros((len(g), 2)))[1].all()


def test_arm_invalid_outside_room_and_inside_object():
    obj = {"kind": "square", "center": (2.0, 0.0), "size": 0.8}
    w = make_world("arm", 0, objects=[obj])
    m = np.array([[0.0, 0.0, 0.0]] * 3)                         # tip at (3, 0)
    t = np.array([[0.0, 0.0], [1.0, 0.0], [-3.5, 0.0]])          # room frame q = 3, 2, 6.5
    s, v = w.sense(m, t)
    assert v.tolist() == [True, False, False]
    assert np.all(np.isfinite(s[0])) and np.all(np.isnan(s[1:]))
    assert s.dtype == np.float32


@pytest.mark.parametrize("name", ["arm", "arm_rgb"])
def test_collect_never_returns_nan_and_counts_discards(name):
    w = make_world(name, 11)
    e = Exploration(w, "MTM", 11)
    b = e.collect(3000)
    assert len(b) == 3000 and b.attempted == 3000 + b.discarded and b.discarded > 0
    for a in (b.m_t, b.s_t, b.m_t1, b.s_t1):
        assert a.dtype == np.float32 and np.all(np.isfinite(a))
    # every kept half is really valid at its recorded translation, and discarded pairs had
    # at least one invalid half: replay all attempted pairs
    e2 = Exploration(w, "MTM", 11)
    motors = w.sample_motor(e2.motor_rng, 2 * b.attempted)
    trans = w.sample_translation(e2.translation_rng, 2 * b.attempted)
    _, v = w.sense(motors, trans)
    assert int((~(v[0::2] & v[1::2])).sum()) == b.discarded
    assert e.counters == {"attempted": b.attempted, "discarded": b.discarded, "valid": 3000}


@pytest.mark.parametrize("name", ["discrete", "arm", "arm_rgb"])
def test_determinism_same_seed(name):
    a, b = make_world(name, 42), make_world(name, 42)
    assert json.dumps(a.describe(), sort_keys=True) == json.dumps(b.describe(), sort_keys=True)
    pa, pb = a.probe_grid(), b.probe_grid()
    assert np.array_equal(pa[0], pb[0]) and np.array_equal(pa[1], pb[1])
    for regime in REGIMES:
        x = Exploration(a, regime, 42).collect(500)
        y = Exploration(b, regime, 42).collect(500)
        for f in ("m_t", "s_t", "m_t1", "s_t1", "translation_t", "translation_t1"):
            assert np.array_equal(getattr(x, f), getattr(y, f)), f
        assert (x.attempted, x.discarded) == (y.attempted, y.discarded)


def test_different_seeds_redraw_everything():
    d0, d1 = make_world("discrete", 0), make_world("discrete", 1)
    assert not np.allclose(d0.table, d1.table)
    a0, a1 = make_world("arm", 0), make_world("arm", 1)
    assert a0.objects != a1.objects
    x = Exploration(a0, "MMT", 0).collect(200)
    y = Exploration(a0, "MMT", 1).collect(200)
    assert not np.array_equal(x.m_t, y.m_t)
    assert not np.array_equal(x.translation_t, y.translation_t)


def test_arm_and_arm_rgb_share_the_room():
    assert make_world("arm", 9).objects == make_world("arm_rgb", 9).objects


def test_describe_is_json():
    for name in ("discrete", "arm", "arm_rgb"):
        d = make_world(name, 2).describe()
        d2 = json.loads(json.dumps(d))
        assert d2["world"] == name and d2["seed"] == 2
        assert d2["sensation_size"] == {"discrete": 4, "arm": 10, "arm_rgb": 48}[name]
        assert len(d2["joint_names"]) == len(d2["motor_low"]) == len(d2["motor_high"]) == 3


@pytest.mark.parametrize("name, params, key", [
    ("arm", {"n_rays": 0}, "n_rays"),
    ("arm", {"n_rays": -3}, "n_rays"),
    ("arm", {"room_width": 0.0}, "room_width"),
    ("arm", {"room_width": float("nan")}, "room_width"),
    ("arm", {"segment_lengths": (1.0, 0.0, 1.0)}, "segment_lengths"),
    ("arm_rgb", {"n_pixels": 0}, "n_pixels"),
    ("arm", {"max_range": -1.0}, "max_range"),
    ("arm", {"bogus": 1}, "bogus"),
    ("arm", {"clear_reach": "yes"}, "clear_reach"),
    ("arm", {"clear_reach": True, "object_size": (2.0, 2.5)}, "clear_reach"),
    ("discrete", {"grid_size": 0}, "grid_size"),
    ("discrete", {"window": 11}, "window"),
])
def test_bad_world_parameters(name, params, key):
    with pytest.raises(SimConfigError) as ei:
        make_world(name, 0, **params)
    msg = str(ei.value)
    assert msg.startswith(f"{key}=") and repr(next(iter(params.values())))[:3] in msg


def test_bad_names_and_regime_and_block_size():
    with pytest.raises(SimConfigError, match=r"^world='flat'"):
        make_world("flat", 0)
    w = make_world("discrete", 0)
    with pytest.raises(SimConfigError, match=r"^regime='XYZ': must be one of MTM, MM, MMT"):
        Exploration(w, "XYZ", 0)
    with pytest.raises(SimConfigError, match=r"^block_size=0"):
        Exploration(w, "MMT", 0, block_size=0)
    assert str(SimConfigError("n_rays", 0, "must be a positive integer")) == "n_rays=0: must be a positive integer"


@pytest.mark.parametrize("name", ["discrete", "arm"])
@pytest.mark.parametrize("bad", [[0.0, 0.0], [0.0, 0.0, 0.0, 0.0], [0.0, float("nan"), 0.0],
                                 [float("inf"), 0.0, 0.0], "abc"])
def test_bad_motor_commands(name, bad):
    w = make_world(name, 0)
    with pytest.raises(SimConfigError, match=r"^motor="):
        w.validate_motor(bad)
    e = Exploration(w, "MM", 0)
    with pytest.raises(SimConfigError, match=r"^motor="):
        e.step(bad)
    assert e.commands == 0


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-math.pi, math.pi), min_size=3, max_size=3),
       st.lists(st.floats(-6, 6), min_size=2, max_size=2))
def test_arm_sense_validity_consistent(m, t):
    w = make_world("arm", 6)
    s, v = w.sense(np.array([m]), np.array([t]))
    q = w.sensor_position(np.array([m])) - np.array([t])
    assert bool(v[0]) == bool(w.is_free(q)[0])
    assert bool(v[0]) == bool(np.all(np.isfinite(s)))
    if v[0]:
        assert np.all((s > 0) & (s <= w.max_range))
