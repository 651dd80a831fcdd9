#!/usr/bin/env python3
"""A picture of the mujoco_arm world: the 3-D room, its objects, the arm at one pose, its rays.

Usage: plot_mujoco_arm.py [--seed 0] [--out docs/results/mujoco_arm_room.png] [--motor a1 a2 a3 a4]
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

from sm_sim import make_world  # noqa: E402


def _box_faces(center, half, yaw) -> list[np.ndarray]:
    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * half
    v = corners @ rot.T + center
    quads = [(0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5)]
    return [v[list(q)] for q in quads]


def _surface(ax, kind: str, center, size, rgba) -> None:
    u, v = np.meshgrid(np.linspace(0, 2 * math.pi, 20), np.linspace(0, 1, 10))
    if kind == "sphere":
        r = size[0]
        th = v * math.pi
        x, y, z = r * np.cos(u) * np.sin(th), r * np.sin(u) * np.sin(th), r * np.cos(th)
    else:
        r, h = size
        x, y, z = r * np.cos(u), r * np.sin(u), (2 * v - 1) * h
    ax.plot_surface(x + center[0], y + center[1], z + center[2], color=rgba[:3], alpha=0.85, linewidth=0)


def arm_points(world, motor: np.ndarray) -> np.ndarray:
    """Room-frame points of the arm at zero translation: base, each joint, the tip."""
    pts = [world.base.copy()]
    b = np.cumsum(motor[1:])
    for length, pitch in zip(world.segment_lengths, b):
        step = length * np.array([math.cos(pitch) * math.cos(motor[0]), math.cos(pitch) * math.sin(motor[0]),
                                  math.sin(pitch)])
        pts.append(pts[-1] + step)
    return np.array(pts)


def plot(world, motor: np.ndarray, out: Path) -> None:
    fig = plt.figure(figsize=(6.4, 5.2), dpi=100)
    ax = fig.add_subplot(projection="3d")
    W, D, H = world.room_size
    faces = [np.array(f) for f in (
        [(-W / 2, -D / 2, 0), (W / 2, -D / 2, 0), (W / 2, D / 2, 0), (-W / 2, D / 2, 0)],
        [(-W / 2, D / 2, 0), (W / 2, D / 2, 0), (W / 2, D / 2, H), (-W / 2, D / 2, H)],
        [(-W / 2, -D / 2, 0), (-W / 2, D / 2, 0), (-W / 2, D / 2, H), (-W / 2, -D / 2, H)])]
    colours = [(0.55, 0.50, 0.45, 0.35), (0.90, 0.80, 0.20, 0.15), (0.85, 0.25, 0.25, 0.15)]
    ax.add_collection3d(Poly3DCollection(faces, facecolors=colours, edgecolors="0.4", linewidths=0.5))
    for o in world.objects:
        if o["kind"] == "box":
            ax.add_collection3d(Poly3DCollection(_box_faces(np.array(o["center"]), np.array(o["size"]), o["yaw"]),
                                                 facecolors=[o["rgba"]], edgecolors="0.2", linewidths=0.3))
        else:
            _surface(ax, o["kind"], o["center"], o["size"], o["rgba"])
    pts = arm_points(world, motor)
    ax.plot([0, 0], [0, 0], [0, world.base[2]], color="0.3", linewidth=5)                    # pedestal
    ax.plot(pts[:, 0], pts[:, 1], pts[:, 2], "-o", color="0.15", linewidth=3, markersize=4)
    s, valid = world.sense(motor, np.zeros(2))
    if valid[0]:
        tip = pts[-1]
        for d, r in zip(world.ray_directions(motor)[0], s[0]):
            end = tip + float(r) * d
            ax.plot([tip[0], end[0]], [tip[1], end[1]], [tip[2], end[2]], color=(1.0, 0.35, 0.1), linewidth=0.8)
            ax.scatter(*end, color=(1.0, 0.35, 0.1), s=4)
    u, v = np.meshgrid(np.linspace(0, 2 * math.pi, 24), np.linspace(0, math.pi, 12))
    R = world.reach
    ax.plot_wireframe(R * np.cos(u) * np.sin(v), R * np.sin(u) * np.sin(v), world.base[2] + R * np.cos(v),
                      color="0.6", linewidth=0.2, alpha=0.5)
    ax.set_xlim(-W / 2, W / 2)
    ax.set_ylim(-D / 2, D / 2)
    ax.set_zlim(0, H)
    ax.set_box_aspect((W, D, H))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.view_init(elev=22, azim=-58)
    ax.set_title(f"mujoco_arm, seed {world.seed}: {len(world.objects)} objects, {world.n_rays} rays "
                 f"fixed in the base frame;\nreach sphere kept clear (grey)", fontsize=9)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("docs/results/mujoco_arm_room.png"))
    ap.add_argument("--motor", type=float, nargs=4, default=[0.6, 0.5, -1.1, 0.4])
    args = ap.parse_args(argv)
    world = make_world("mujoco_arm", args.seed)
    plot(world, np.array(args.motor), args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
