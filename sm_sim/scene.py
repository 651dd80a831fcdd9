"""The world as something to look at: marker specs of the room, the arm, its rays, the grid.

Pure numpy (no ROS): the simulator node turns these specs (plain mappings, the format of
``sm_msgs_py.codecs.encode_markers``) into a ``visualization_msgs/MarkerArray`` in the fixed frame
``sm_world``. That frame is the room's (arm: origin at the room centre, x right, y up; discrete:
cell (i, j) of the torus centred at (i, j)). The environment's translation t moves the room by t
relative to the arm base, so in the room frame the base sits at -t and the sensor at q = p - t.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from .worlds.arm import ArmWorld
from .worlds.base import World
from .worlds.discrete import DiscreteWorld

ARM_COLOUR = (0.2, 0.2, 0.2, 1.0)
RAY_COLOUR = (1.0, 0.3, 0.1, 0.9)
SENSOR_COLOUR = (1.0, 1.0, 1.0, 1.0)
CIRCLE_SIDES = 32


def arm_joints(world: ArmWorld, motor: Any, translation: Any) -> np.ndarray:
    """(n_joints + 1, 2) room-frame points of the arm: base, each joint's end, the tip (sensor) last.

    Forward kinematics with accumulated relative angles, as :meth:`ArmWorld.sensor_position`:
    the last row minus the first is p, and the first is -t.
    """
    m = world.validate_motor(motor)[0]
    t = world.validate_translation(translation, 1)[0]
    a = np.cumsum(m)
    steps = world.segment_lengths[:, None] * np.stack([np.cos(a), np.sin(a)], axis=1)
    return np.vstack([np.zeros((1, 2)), np.cumsum(steps, axis=0)]) - t


def _fan(vertices: np.ndarray) -> np.ndarray:
    """Triangles (3k, 2) of a convex polygon, fanned from its first vertex."""
    tri = [(vertices[0], vertices[i], vertices[i + 1]) for i in range(1, len(vertices) - 1)]
    return np.array(tri).reshape(-1, 2)


def _object_triangles(obj: dict) -> np.ndarray:
    if obj["kind"] == "circle":
        k = 2 * math.pi * np.arange(CIRCLE_SIDES) / CIRCLE_SIDES
        v = np.asarray(obj["center"]) + obj["size"] * np.stack([np.cos(k), np.sin(k)], axis=1)
        return _fan(v)
    return _fan(np.asarray(obj["vertices"], dtype=np.float64))


def arm_scene(world: ArmWorld, motor: Any, translation: Any, sensation: Any = None) -> list[dict]:
    """Walls (their camera colours), objects (filled, their colours), the arm at ``motor``, the sensor,
    its rays and the translation. Rays: a distance sensation gives their lengths; otherwise (camera, or
    no sensation given) they are cast from the sensor, and a camera's rays take its pixels' colours.
    No rays when the sensor is not free (outside the room or inside an object)."""
    h = world.half
    joints = arm_joints(world, motor, translation)
    t = world.validate_translation(translation, 1)[0]
    corners = {"left": ((-h, h), (-h, -h)), "right": ((h, -h), (h, h)),
               "bottom": ((-h, -h), (h, -h)), "top": ((h, h), (-h, h))}
    from .worlds.arm import WALL_COLOURS, WALL_NAMES
    walls = np.array([p for name in WALL_NAMES for p in corners[name]])
    specs: list[dict] = [
        {"ns": "walls", "type": "line_list", "points": walls, "colors": np.repeat(WALL_COLOURS, 2, axis=0),
         "scale": (0.08, 0.0, 0.0)},
    ]
    if world.objects:
        tris = [_object_triangles(o) for o in world.objects]
        cols = np.vstack([np.repeat(np.asarray(o["colour"])[None], len(tr), axis=0) for o, tr in zip(world.objects, tris)])
        pts = np.vstack(tris)
        specs.append({"ns": "objects", "type": "triangle_list", "points": np.hstack([pts, np.full((len(pts), 1), -0.01)]),
                      "colors": cols, "scale": (1.0, 1.0, 1.0)})
    specs += [
        {"ns": "arm", "type": "line_strip", "points": joints, "color": ARM_COLOUR, "scale": (0.06, 0.0, 0.0)},
        {"ns": "joints", "type": "sphere_list", "points": joints[:-1], "color": ARM_COLOUR, "scale": (0.15,) * 3},
        {"ns": "sensor", "type": "sphere", "position": (*joints[-1], 0.0), "color": SENSOR_COLOUR, "scale": (0.2,) * 3},
    ]
    q = joints[-1]
    if bool(world.is_free(q)[0]):
        dist, sid = world.cast(q[None])
        dist, sid = dist[0], sid[0]
        colors = None
        if world.sensation_kind == "distance" and sensation is not None:
            dist = np.asarray(sensation, dtype=np.float64).reshape(-1)
            if dist.shape != (len(world.ray_dirs),):
                raise ValueError(f"sensation: {dist.shape} values for {len(world.ray_dirs)} rays")
        elif world.sensation_kind == "rgb":
            colours = (np.asarray(sensation, dtype=np.float64).reshape(-1, 3) if sensation is not None else
                       np.where(sid[:, None] >= 0, world.surface_colours[np.maximum(sid, 0)], 0.0))
            colors = np.repeat(np.clip(colours, 0.0, 1.0), 2, axis=0)
        ends = q + dist[:, None] * world.ray_dirs
        rays = np.empty((2 * len(ends), 2))
        rays[0::2], rays[1::2] = q, ends
        spec = {"ns": "rays", "type": "line_list", "points": rays, "scale": (0.03, 0.0, 0.0)}
        if colors is not None:
            spec["colors"] = colors
        else:
            spec["color"] = RAY_COLOUR
        specs.append(spec)
    specs += _translation_specs(np.zeros(2), -t, t, text_at=(-h, h + 0.5))
    return specs


def _translation_specs(start: np.ndarray, end: np.ndarray, t: np.ndarray, text_at: tuple) -> list[dict]:
    specs = [{"ns": "translation_label", "type": "text", "text": f"translation ({t[0]:+.2f}, {t[1]:+.2f})",
              "position": (text_at[0], text_at[1], 0.0), "scale": (0.0, 0.0, 0.5), "color": (1.0, 1.0, 1.0, 1.0)}]
    if np.linalg.norm(end - start) > 1e-9:
        specs.append({"ns": "translation", "type": "arrow", "points": np.array([start, end]),
                      "color": (0.3, 0.9, 1.0, 0.9), "scale": (0.05, 0.15, 0.2)})
    return specs


def grid_colours(world: DiscreteWorld) -> np.ndarray:
    """(g, g, 3) cell colours in [0, 1]: the first three sensory channels, each min-max scaled."""
    tab = world.table[..., :3].astype(np.float64)
    if tab.shape[-1] < 3:
        tab = np.concatenate([tab, np.zeros(tab.shape[:2] + (3 - tab.shape[-1],))], axis=-1)
    lo, hi = tab.min(axis=(0, 1)), tab.max(axis=(0, 1))
    return (tab - lo) / np.where(hi > lo, hi - lo, 1.0)


def discrete_scene(world: DiscreteWorld, motor: Any, translation: Any, sensation: Any = None) -> list[dict]:
    """The torus grid coloured by its channels, the explored window (cells (p + t) mod g of every
    reachable p, a translucent white layer), the sensor's current cell and the translation."""
    g, w = world.grid_size, world.window
    t = np.rint(world.validate_translation(translation, 1)[0]).astype(np.int64)
    p = world.sensor_position(motor)[0].astype(np.int64)
    ii, jj = np.meshgrid(np.arange(g), np.arange(g), indexing="ij")
    cells = np.stack([ii.ravel(), jj.ravel(), np.zeros(g * g)], axis=1).astype(np.float64)
    wi, wj = np.meshgrid(np.arange(w), np.arange(w), indexing="ij")
    window = (np.stack([wi.ravel(), wj.ravel()], axis=1) + t) % g
    cell = (p + t) % g
    specs = [
        {"ns": "grid", "type": "cube_list", "points": cells, "colors": grid_colours(world).reshape(-1, 3),
         "scale": (0.95, 0.95, 0.05)},
        {"ns": "window", "type": "cube_list", "points": np.hstack([window, np.full((len(window), 1), 0.05)]),
         "color": (1.0, 1.0, 1.0, 0.35), "scale": (0.95, 0.95, 0.02)},
        {"ns": "sensor", "type": "cube", "position": (float(cell[0]), float(cell[1]), 0.1),
         "color": SENSOR_COLOUR, "scale": (0.5, 0.5, 0.2)},
    ]
    specs += _translation_specs(np.zeros(2), t.astype(np.float64), t.astype(np.float64), text_at=(0.0, g + 0.2))
    return specs


def scene(world: World, motor: Any, translation: Any, sensation: Any = None) -> list[dict]:
    """Marker specs of ``world`` at one motor state and translation (frame ``sm_world``)."""
    if isinstance(world, ArmWorld):
        return arm_scene(world, motor, translation, sensation)
    if isinstance(world, DiscreteWorld):
        return discrete_scene(world, motor, translation, sensation)
    from .worlds.mujoco_arm import MujocoArmWorld
    if isinstance(world, MujocoArmWorld):
        from .worlds.mujoco_scene import mujoco_arm_scene  # its markers need no MuJoCo import
        return mujoco_arm_scene(world, motor, translation, sensation)
    raise TypeError(f"no scene for world {world!r}")
