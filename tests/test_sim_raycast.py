"""Ray distances of the arm world: analytic cases and agreement with pymunk's own queries."""
import math

import numpy as np
import pytest

from sm_sim import make_world


def _dirs_index(world, angle):
    return int(np.argmin(np.abs(np.angle(np.exp(1j * (world.ray_angles - angle))))))


def test_wall_straight_ahead_empty_room():
    w = make_world("arm", 0, objects=[], n_rays=4)   # rays at 0, 90, 180, 270 degrees
    q = np.array([[1.5, -2.0]])
    d, sid = w.cast(q)
    # right wall at x=6, top at y=6, left at x=-6, bottom at y=-6
    np.testing.assert_allclose(d[0], [4.5, 8.0, 7.5, 4.0], atol=1e-12)
    assert sid[0].tolist() == [1, 3, 0, 2]


def test_oblique_wall_distance():
    w = make_world("arm", 0, objects=[], n_rays=8)
    d, _ = w.cast(np.array([[0.0, 0.0]]))
    # 45-degree ray from the centre meets the corner at distance 6*sqrt(2)
    assert d[0, 1] == pytest.approx(6 * math.sqrt(2), abs=1e-9)
    assert d[0, 0] == pytest.approx(6.0, abs=1e-12)


def test_circle_of_known_radius_ahead():
    w = make_world("arm", 0, objects=[{"kind": "circle", "center": (4.0, 1.0), "size": 1.25}], n_rays=10)
    d, sid = w.cast(np.array([[0.5, 1.0]]))
    # ray along +x: surface at x = 4 - 1.25 = 2.75 -> distance 2.25
    assert d[0, 0] == pytest.approx(2.25, abs=1e-12)
    assert sid[0, 0] == 4
    # ray along -x unaffected: left wall at distance 6.5
    i = _dirs_index(w, math.pi)
    assert d[0, i] == pytest.approx(6.5, abs=1e-12)


def test_square_face_ahead():
    # square with circumradius sqrt(2), angle pi/4 -> axis-aligned, faces at x = 3 +- 1
    w = make_world("arm", 0, objects=[{"kind": "square", "center": (3.0, 0.0), "size": math.sqrt(2),
                                       "angle": math.pi / 4}], n_rays=4)
    d, sid = w.cast(np.array([[0.0, 0.2]]))
    assert d[0, 0] == pytest.approx(2.0, abs=1e-12)
    assert sid[0, 0] == 4


def test_max_range_caps_distance():
    w = make_world("arm", 0, objects=[], n_rays=4, max_range=3.0)
    d, sid = w.cast(np.array([[0.0, 0.0]]))
    assert np.all(d == 3.0) and np.all(sid == -1)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_vectorised_caster_matches_pymunk(seed):
    w = make_world("arm", seed, n_rays=12, n_objects=(6, 8))
    rng = np.random.default_rng(100 + seed)
    q = rng.uniform(-w.half, w.half, (400, 2))
    q = q[w.is_free(q)][:150]
    assert len(q) > 50
    d, sid = w.cast(q)
    ref = np.array([[w.pymunk_cast(qi, di)[0] for di in w.ray_dirs] for qi in q])
    ref_sid = np.array([[w.pymunk_cast(qi, di)[1] for di in w.ray_dirs] for qi in q])
    np.testing.assert_allclose(d, ref, atol=1e-6 * w.max_range, rtol=0)
    # the surface hit agrees too (except for exact ties at corners)
    assert np.mean(sid == ref_sid) > 0.995


def test_free_space_matches_pymunk_point_query():
    w = make_world("arm", 5, n_objects=(8, 8))
    rng = np.random.default_rng(7)
    q = rng.uniform(-w.half, w.half, (2000, 2))
    free = w.is_free(q)
    import pymunk
    inside = np.array([any(s.point_query(tuple(p)).distance < 0 for s in w.space.shapes
                           if not isinstance(s, pymunk.Segment)) for p in q])
    assert np.array_equal(free, ~inside)
    assert (~free).sum() > 20     # some points really are inside objects


def test_rgb_pixels_are_surface_colours():
    from sm_sim.worlds.arm import WALL_COLOURS
    c = 3.0 * np.array([math.cos(math.pi / 8), math.sin(math.pi / 8)])
    obj = {"kind": "circle", "center": tuple(c), "size": 0.5, "colour": (0.1, 0.2, 0.3)}
    w = make_world("arm_rgb", 0, objects=[obj], n_pixels=8)
    # pixel angles pi/2 - pi + 2pi(k+0.5)/8 = -3pi/8, -pi/8, pi/8, ..., 11pi/8
    np.testing.assert_allclose(w.ray_angles, -3 * math.pi / 8 + math.pi / 4 * np.arange(8))
    m = np.array([[0.0, 2 * math.pi / 3, 2 * math.pi / 3]])      # closed triangle: tip at the base
    np.testing.assert_allclose(w.sensor_position(m), [[0.0, 0.0]], atol=1e-12)
    s, v = w.sense(m, np.zeros((1, 2)))
    assert v[0] and s.shape == (1, 24) and s.dtype == np.float32
    left, right, bottom, top = WALL_COLOURS
    expected = np.array([bottom, right, obj["colour"], top, top, left, left, bottom])
    np.testing.assert_allclose(s[0].reshape(8, 3), expected, atol=1e-7)
    # moving the room by -c puts the sensor inside the circle: no sensation
    s, v = w.sense(m, -c[None])
    assert not v[0] and np.all(np.isnan(s[0]))
