"""The mujoco_arm world as something to look at: marker specs (the format of
``sm_msgs_py.codecs.encode_markers``, as :mod:`sm_sim.scene` makes for the planar worlds).

Frame ``sm_world`` is the room's (origin at the floor's centre, z up). The translation t moves the
room by (tx, ty, 0) relative to the arm base, so in the room frame the base sits at base - t and the
tip at q = base + p - t. Pure numpy: marker types have no orientation, so objects are triangles.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from .mujoco_arm import SURFACE_NAMES, WALL_RGBA, MujocoArmWorld

ARM_COLOUR = (0.2, 0.2, 0.2, 1.0)
RAY_COLOUR = (1.0, 0.3, 0.1, 0.9)
SIDES = 16


def _box_triangles(center: np.ndarray, half: np.ndarray, yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    v = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64) * half
    v = v @ rot.T + center
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    return np.array([[v[a], v[b], v[c_]] for q in quads for a, b, c_ in ((q[0], q[1], q[2]), (q[0], q[2], q[3]))]
                    ).reshape(-1, 3)


def _revolved(center: np.ndarray, profile: np.ndarray) -> np.ndarray:
    """Triangles of a surface of revolution about z: profile rows (radius, z) from bottom to top."""
    a = 2 * math.pi * np.arange(SIDES + 1) / SIDES
    ring = [np.stack([r * np.cos(a), r * np.sin(a), np.full_like(a, z)], axis=1) + center for r, z in profile]
    tris = []
    for lo, hi in zip(ring, ring[1:]):
        for k in range(SIDES):
            tris += [lo[k], lo[k + 1], hi[k + 1], lo[k], hi[k + 1], hi[k]]
    return np.array(tris)


def object_triangles(obj: dict) -> np.ndarray:
    """(3k, 3) triangles of one object of the world's room (box, sphere or upright cylinder)."""
    c = np.asarray(obj["center"], dtype=np.float64)
    size = obj["size"]
    if obj["kind"] == "box":
        return _box_triangles(c, np.asarray(size, dtype=np.float64), obj["yaw"])
    if obj["kind"] == "sphere":
        th = np.linspace(0.0, math.pi, SIDES // 2 + 1)
        return _revolved(c, np.stack([size[0] * np.sin(th), -size[0] * np.cos(th)], axis=1))
    r, h = size
    return _revolved(c, np.array([[0.0, -h], [r, -h], [r, h], [0.0, h]]))


def arm_points(world: MujocoArmWorld, motor: Any, translation: Any) -> np.ndarray:
    """(n_joints + 1, 3) room-frame points: the base, the end of each link, the tip last."""
    m = world.validate_motor(motor)[0]
    t = world.validate_translation(translation, 1)[0]
    b = np.cumsum(m[1:])
    steps = world.segment_lengths[:, None] * np.stack([np.cos(b) * math.cos(m[0]), np.cos(b) * math.sin(m[0]),
                                                       np.sin(b)], axis=1)
    pts = np.vstack([np.zeros((1, 3)), np.cumsum(steps, axis=0)]) + world.base
    pts[:, :2] -= t
    return pts


def mujoco_arm_scene(world: MujocoArmWorld, motor: Any, translation: Any, sensation: Any = None) -> list[dict]:
    """Room edges (wall colours), objects (filled), the arm and pedestal at ``motor``, the tip, its
    rays (lengths from a given distance sensation, else cast) and the translation's label. No rays
    when the tip is not free."""
    W, D, H = world.room_size
    x, y = W / 2, D / 2
    corners = np.array([[sx * x, sy * y, z] for z in (0.0, H) for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
    edges = [(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7)]
    floor_rgba = WALL_RGBA[SURFACE_NAMES[0]]
    specs: list[dict] = [{"ns": "room", "type": "line_list", "points": np.array([corners[i] for e in edges for i in e]),
                          "color": (0.8, 0.8, 0.8, 1.0), "scale": (0.02, 0.0, 0.0)},
                         {"ns": "floor", "type": "triangle_list", "scale": (1.0, 1.0, 1.0),
                          "color": (*floor_rgba[:3], 0.6),
                          "points": corners[[0, 1, 2, 0, 2, 3]] - np.array([0.0, 0.0, 0.001])}]
    if world.objects:
        tris = [object_triangles(o) for o in world.objects]
        cols = np.vstack([np.repeat(np.asarray(o["rgba"])[None], len(tr), axis=0) for o, tr in zip(world.objects, tris)])
        specs.append({"ns": "objects", "type": "triangle_list", "points": np.vstack(tris), "colors": cols,
                      "scale": (1.0, 1.0, 1.0)})
    t = world.validate_translation(translation, 1)[0]
    pts = arm_points(world, motor, t)
    foot = pts[0] - np.array([0.0, 0.0, world.base_height])
    specs += [
        {"ns": "pedestal", "type": "line_strip", "points": np.array([foot, pts[0]]), "color": ARM_COLOUR,
         "scale": (0.12, 0.0, 0.0)},
        {"ns": "arm", "type": "line_strip", "points": pts, "color": ARM_COLOUR, "scale": (0.05, 0.0, 0.0)},
        {"ns": "joints", "type": "sphere_list", "points": pts[:-1], "color": ARM_COLOUR, "scale": (0.08,) * 3},
        {"ns": "sensor", "type": "sphere", "position": tuple(pts[-1]), "color": (1.0, 1.0, 1.0, 1.0),
         "scale": (0.06,) * 3},
    ]
    q = pts[-1]
    if bool(world.is_free(q)[0]):
        dirs = world.ray_directions(motor)[0]
        if sensation is not None:
            dist = np.asarray(sensation, dtype=np.float64).reshape(-1)
            if dist.shape != (world.n_rays,):
                raise ValueError(f"sensation: {dist.shape} values for {world.n_rays} rays")
        else:
            dist = world.cast(q[None], None if world.ray_frame == "base" else dirs[None])[0][0]
        rays = np.empty((2 * world.n_rays, 3))
        rays[0::2], rays[1::2] = q, q + dist[:, None] * dirs
        specs.append({"ns": "rays", "type": "line_list", "points": rays, "color": RAY_COLOUR, "scale": (0.01, 0.0, 0.0)})
    specs.append({"ns": "translation_label", "type": "text", "text": f"translation ({t[0]:+.2f}, {t[1]:+.2f})",
                  "position": (-x, y, H + 0.3), "scale": (0.0, 0.0, 0.25), "color": (1.0, 1.0, 1.0, 1.0)})
    return specs
