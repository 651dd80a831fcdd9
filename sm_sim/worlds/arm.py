"""Arm in a room: a pymunk room with random objects and a vectorised numpy ray caster."""
from __future__ import annotations

import math
import numbers
from typing import Any, Sequence

import numpy as np
import pymunk

from ..errors import SimConfigError, check_positive_float, check_positive_int
from ..seeding import noise_stream, streams
from .base import World

WALL_NAMES = ("left", "right", "bottom", "top")
# Fixed, distinct wall colours (RGB in [0, 1]) for the camera variant: left, right, bottom, top.
WALL_COLOURS = np.array([[0.85, 0.25, 0.25], [0.25, 0.75, 0.30], [0.25, 0.35, 0.85], [0.90, 0.80, 0.20]])
OBJECT_KINDS = ("square", "circle", "triangle")


def _check_range(name: str, value: Any, integer: bool) -> tuple:
    try:
        lo, hi = value
    except (TypeError, ValueError):
        raise SimConfigError(name, value, "must be a pair (low, high)") from None
    kind = numbers.Integral if integer else numbers.Real
    for v in (lo, hi):
        if isinstance(v, bool) or not isinstance(v, kind) or not math.isfinite(v):
            raise SimConfigError(name, value, f"must be a pair of finite {'integers' if integer else 'numbers'}")
    if lo > hi or lo < 0 or (not integer and lo <= 0):
        raise SimConfigError(name, value, "must satisfy 0 < low <= high" if not integer else "must satisfy 0 <= low <= high")
    return (int(lo), int(hi)) if integer else (float(lo), float(hi))


class ArmWorld(World):
    """Three-segment arm exploring a square room (paper: "Arm in a room").

    Geometry (room frame, origin = room centre):
    * A square room of width ``room_width`` (12) bounded by 4 static pymunk segment walls.
    * ``n_objects`` (3..8, uniform) static objects: squares / triangles (pymunk.Poly) and
      circles (pymunk.Circle); kind uniform, size (circumradius / radius) uniform in
      ``object_size`` (0.5..1.5), random rotation, position uniform such that the object lies
      fully inside the room and, with ``clear_reach`` (default), outside the disk the tip can
      reach at the initial position (radius = sum of the segment lengths: no object is built on
      the arm; the centre is redrawn until it is); objects may overlap each other. Colour uniform
      RGB in [0, 1]. ``objects=[{"kind", "center", "size", "angle", "colour"}, ...]`` replaces
      the random objects by given ones (tests, pictures). The room is drawn from the seed's world stream, so "arm" and "arm_rgb"
      with the same seed share the same room.
    * The arm base sits at the room centre at zero translation. Joint angles (relative, each in
      [-pi, pi]) are accumulated: p = sum_i L_i (cos(a1+..+ai), sin(a1+..+ai)). A translation t
      moves the whole room by t relative to the base: the sensor is at q = p - t in the room frame.
    * Translation uniform over [-A, A]^2 with A = ``translation_amplitude``, the largest
      displacement along each axis from the initial position (default room_width, 12: the
      paper's "maximal amplitude equal to its size"; docs/sim.md argues the reading). The
      project's earlier default, a square of side 12 (A = 6), is ``translation_amplitude=6``.
    * Invalid: q outside the room (on or beyond a wall) or inside / on an object.

    Sensors (fixed world orientation, so the sensor only translates):
    * "arm" (``sensation_kind="distance"``): ``n_rays`` (10) rays at angles 2*pi*k/n_rays from
      +x; each reading is the distance to the first surface, capped at ``max_range`` (default
      the room diagonal) when nothing is hit closer.
    * "arm_rgb" (``sensation_kind="rgb"``): a 1-D camera of ``n_pixels`` (16) pixel rays at
      angles pi/2 - fov/2 + fov*(k+0.5)/n_pixels (``fov_deg``, default 360); each pixel is the
      RGB colour of the first surface its ray meets (black beyond max_range); layout
      [r0, g0, b0, r1, g1, b1, ...] -> 3*n_pixels values.
    * ``sensor_noise`` (default 0): Gaussian noise on every reading, its standard deviation a
      fraction of the sensor's range (``max_range`` for distances, 1 for colours), readings then
      clipped to that range; drawn from the seed's own noise stream in the order of ``sense``
      calls (beyond the paper: do the results survive a noisy sensor?).
    """

    joint_names: list[str]

    def __init__(self, seed: int, sensor: str = "distance", room_width: float = 12.0,
                 segment_lengths: Sequence[float] = (1.0, 1.0, 1.0), n_rays: int = 10, n_pixels: int = 16,
                 fov_deg: float = 360.0, max_range: float | None = None, n_objects: tuple = (3, 8),
                 object_size: tuple = (0.5, 1.5), translation_amplitude: float | None = None,
                 chunk_size: int = 1024, objects: Sequence[dict] | None = None, clear_reach: bool = True,
                 sensor_noise: float = 0.0):
        if sensor not in ("distance", "rgb"):
            raise SimConfigError("sensor", sensor, "must be one of distance, rgb")
        self.sensor = sensor
        self.name = "arm" if sensor == "distance" else "arm_rgb"
        self.sensation_kind = sensor
        self.room_width = check_positive_float("room_width", room_width)
        try:
            lengths = [float(x) for x in segment_lengths]
        except (TypeError, ValueError):
            raise SimConfigError("segment_lengths", segment_lengths, "must be a sequence of positive numbers") from None
        if not lengths or any(not math.isfinite(x) or x <= 0 for x in lengths):
            raise SimConfigError("segment_lengths", segment_lengths, "must be a non-empty sequence of positive numbers")
        self.segment_lengths = np.array(lengths)
        self.n_rays = check_positive_int("n_rays", n_rays)
        self.n_pixels = check_positive_int("n_pixels", n_pixels)
        self.fov_deg = check_positive_float("fov_deg", fov_deg)
        if self.fov_deg > 360.0:
            raise SimConfigError("fov_deg", fov_deg, "must be at most 360")
        self.max_range = (self.room_width * math.sqrt(2.0) if max_range is None
                          else check_positive_float("max_range", max_range))
        self.n_objects_range = _check_range("n_objects", n_objects, integer=True)
        self.object_size_range = _check_range("object_size", object_size, integer=False)
        if 2 * self.object_size_range[1] >= self.room_width:
            raise SimConfigError("object_size", object_size, f"must fit inside room_width={self.room_width}")
        self.translation_amplitude = (self.room_width if translation_amplitude is None
                                      else check_positive_float("translation_amplitude", translation_amplitude))
        self.chunk_size = check_positive_int("chunk_size", chunk_size)
        if not isinstance(clear_reach, (bool, np.bool_)):
            raise SimConfigError("clear_reach", clear_reach, "must be true or false")
        self.clear_reach = bool(clear_reach)
        self.sensor_noise = float(sensor_noise) if isinstance(sensor_noise, (int, float)) and not isinstance(
            sensor_noise, bool) else sensor_noise
        if not isinstance(self.sensor_noise, float) or not math.isfinite(self.sensor_noise) or self.sensor_noise < 0:
            raise SimConfigError("sensor_noise", sensor_noise, "must be a finite number >= 0 (a fraction of the range)")
        self._noise_rng = noise_stream(seed)
        self.reach = float(sum(lengths))
        if self.clear_reach and self.reach + 2 * self.object_size_range[0] >= self.room_width / 2:
            raise SimConfigError("clear_reach", clear_reach, f"no room for an object between the arm's reach "
                                 f"{self.reach} and the walls at {self.room_width / 2}")
        self.seed = int(seed)
        nj = len(lengths)
        self.joint_names = [f"joint{i + 1}" for i in range(nj)]
        self.motor_low = np.full(nj, -math.pi)
        self.motor_high = np.full(nj, math.pi)
        self.half = self.room_width / 2.0

        if sensor == "distance":
            self.sensation_size = self.n_rays
            ang = 2.0 * math.pi * np.arange(self.n_rays) / self.n_rays
        else:
            self.sensation_size = 3 * self.n_pixels
            fov = math.radians(self.fov_deg)
            ang = math.pi / 2 - fov / 2 + fov * (np.arange(self.n_pixels) + 0.5) / self.n_pixels
        self.ray_angles = ang
        self.ray_dirs = np.stack([np.cos(ang), np.sin(ang)], axis=1)

        self._fixed_objects = None if objects is None else self._check_objects(objects)
        self._build_room(streams(seed).world)
        self._precompute()

    # -- room ---------------------------------------------------------------------------
    def _check_objects(self, objects: Sequence[dict]) -> list[dict]:
        out = []
        for i, o in enumerate(objects):
            try:
                kind = o["kind"]
                cx, cy = (float(x) for x in o["center"])
                size = float(o["size"])
                angle = float(o.get("angle", 0.0))
                colour = [float(c) for c in o.get("colour", (0.5, 0.5, 0.5))]
            except (KeyError, TypeError, ValueError):
                raise SimConfigError(f"objects[{i}]", o, "must be a dict with kind, center (x, y), size"
                                     " and optional angle, colour (r, g, b)") from None
            if kind not in OBJECT_KINDS:
                raise SimConfigError(f"objects[{i}].kind", kind, f"must be one of {', '.join(OBJECT_KINDS)}")
            if not (math.isfinite(size) and size > 0):
                raise SimConfigError(f"objects[{i}].size", o["size"], "must be a positive finite number")
            if len(colour) != 3 or not all(0.0 <= c <= 1.0 for c in colour):
                raise SimConfigError(f"objects[{i}].colour", o.get("colour"), "must be 3 values in [0, 1]")
            if not all(math.isfinite(v) for v in (cx, cy, angle)):
                raise SimConfigError(f"objects[{i}]", o, "center and angle must be finite")
            out.append((kind, cx, cy, size, angle, np.array(colour)))
        return out

    def _build_room(self, rng: np.random.Generator) -> None:
        h = self.half
        if self._fixed_objects is not None:
            drawn = self._fixed_objects
        else:
            lo, hi = self.n_objects_range
            count = int(rng.integers(lo, hi + 1))
            drawn = []
            for _ in range(count):
                kind = OBJECT_KINDS[int(rng.integers(0, 3))]
                size = float(rng.uniform(*self.object_size_range))
                cx, cy = rng.uniform(-h + size, h - size, 2)
                # clear_reach: redraw the centre until the object's bounding circle stays out of
                # the disk the tip can reach at the initial position (no object on the arm).
                while self.clear_reach and math.hypot(cx, cy) <= self.reach + size:
                    cx, cy = rng.uniform(-h + size, h - size, 2)
                angle = float(rng.uniform(0.0, 2 * math.pi))
                colour = rng.uniform(0.0, 1.0, 3)
                drawn.append((kind, float(cx), float(cy), size, angle, colour))
        self.objects: list[dict] = []
        for kind, cx, cy, size, angle, colour in drawn:
            obj = {"kind": kind, "center": [float(cx), float(cy)], "size": size, "angle": angle,
                   "colour": [float(c) for c in colour]}
            if kind != "circle":
                nv = 4 if kind == "square" else 3
                a = angle + 2 * math.pi * np.arange(nv) / nv      # counter-clockwise
                obj["vertices"] = [[float(cx + size * math.cos(t)), float(cy + size * math.sin(t))] for t in a]
            self.objects.append(obj)

        space = pymunk.Space()
        body = space.static_body
        corners = [(-h, -h), (h, -h), (h, h), (-h, h)]
        walls = {"bottom": (corners[0], corners[1]), "right": (corners[1], corners[2]),
                 "top": (corners[2], corners[3]), "left": (corners[3], corners[0])}
        shapes = []
        for name in WALL_NAMES:
            seg = pymunk.Segment(body, walls[name][0], walls[name][1], 0.0)
            seg.surface_id = WALL_NAMES.index(name)
            shapes.append(seg)
        for i, obj in enumerate(self.objects):
            if obj["kind"] == "circle":
                shp = pymunk.Circle(body, obj["size"], tuple(obj["center"]))
            else:
                shp = pymunk.Poly(body, [tuple(v) for v in obj["vertices"]], radius=0.0)
            shp.surface_id = 4 + i
            shapes.append(shp)
        space.add(*shapes)
        self.space = space

    def _precompute(self) -> None:
        polys = [(i, o) for i, o in enumerate(self.objects) if o["kind"] != "circle"]
        circles = [(i, o) for i, o in enumerate(self.objects) if o["kind"] == "circle"]
        # Polygons padded to 4 vertices (a triangle repeats its last vertex: a zero-length edge
        # that never hits and passes the inside test), edges counter-clockwise.
        A, B, sid = [], [], []
        for i, o in polys:
            v = np.array(o["vertices"])
            if len(v) == 3:
                v = np.vstack([v, v[-1:]])
            A.append(v)
            B.append(np.roll(v, -1, axis=0))
            sid.append(np.full(4, 4 + i))
        self._A = np.concatenate(A) if A else np.zeros((0, 2))
        E = (np.concatenate(B) if B else np.zeros((0, 2))) - self._A
        self._E = E
        self._edge_sid = np.concatenate(sid) if sid else np.zeros(0, dtype=np.int64)
        self._n_poly = len(polys)
        d = self.ray_dirs
        denom = d[:, 0:1] * E[None, :, 1] - d[:, 1:2] * E[None, :, 0]             # (R, S) cross(d, E)
        with np.errstate(divide="ignore"):
            inv = np.where(np.abs(denom) > 1e-15, 1.0 / np.where(denom == 0, 1.0, denom), np.nan)
        self._inv = inv
        A_ = self._A
        self._cAd = (A_[None, :, 0] * d[:, 1:2] - A_[None, :, 1] * d[:, 0:1]) * inv  # cross(A, d)/denom
        self._cAE = A_[:, 0] * E[:, 1] - A_[:, 1] * E[:, 0]                           # cross(A, E)
        self._C = np.array([o["center"] for _, o in circles]).reshape(-1, 2)
        self._r2 = np.array([o["size"] ** 2 for _, o in circles])
        self._circle_sid = np.array([4 + i for i, _ in circles], dtype=np.int64)
        self._Cd = self._C @ d.T                                                     # (K, R)
        # walls: distance along each ray to the wall it points at, per axis
        with np.errstate(divide="ignore"):
            self._wx = np.where(d[:, 0] >= 0, self.half, -self.half)
            self._wy = np.where(d[:, 1] >= 0, self.half, -self.half)
            self._inv_dx = np.where(d[:, 0] != 0, 1.0 / np.where(d[:, 0] == 0, 1.0, d[:, 0]), np.inf)
            self._inv_dy = np.where(d[:, 1] != 0, 1.0 / np.where(d[:, 1] == 0, 1.0, d[:, 1]), np.inf)
        self._sid_x = np.where(d[:, 0] >= 0, 1, 0)   # right / left
        self._sid_y = np.where(d[:, 1] >= 0, 3, 2)   # top / bottom
        self.surface_colours = np.vstack([WALL_COLOURS] + [np.array(o["colour"])[None] for o in self.objects])

    def params(self) -> dict:
        return {"room_width": self.room_width, "segment_lengths": self.segment_lengths.tolist(),
                "n_rays": self.n_rays, "n_pixels": self.n_pixels, "fov_deg": self.fov_deg,
                "max_range": self.max_range, "n_objects": list(self.n_objects_range),
                "object_size": list(self.object_size_range),
                "translation_amplitude": self.translation_amplitude,
                "translation_range": [-self.translation_amplitude, self.translation_amplitude],
                "clear_reach": self.clear_reach, "sensor_noise": self.sensor_noise,
                "ray_angles": [float(a) for a in self.ray_angles],
                "wall_colours": WALL_COLOURS.tolist(), "objects": self.objects}

    # -- kinematics and sampling ----------------------------------------------------------
    def sample_motor(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """(n, n_joints) relative joint angles uniform over [-pi, pi] (one float draw each)."""
        return self.motor_low + (self.motor_high - self.motor_low) * rng.random((n, self.n_motors))

    def sample_translation(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """(n, 2) uniform over [-A, A]^2 (written 2A r - A: with A = 6 the earlier default's draws, bit for bit)."""
        a = self.translation_amplitude
        return (2.0 * a) * rng.random((n, 2)) - a

    def _fk(self, m: np.ndarray) -> np.ndarray:
        a = np.ascontiguousarray(np.cumsum(m, axis=1))
        c, s = np.cos(a), np.sin(a)
        p = np.zeros((m.shape[0], 2))
        for i, L in enumerate(self.segment_lengths):
            p[:, 0] += L * c[:, i]
            p[:, 1] += L * s[:, i]
        return p

    def sensor_position(self, motor: np.ndarray) -> np.ndarray:
        """Egocentric tip position p (n, 2) relative to the arm base (always defined)."""
        return self._fk(self.validate_motor(motor))

    # -- geometry queries (room frame) ----------------------------------------------------
    def is_free(self, q: np.ndarray) -> np.ndarray:
        """(n,) True where room-frame point q is strictly inside the room and outside every object."""
        q = np.asarray(q, dtype=np.float64).reshape(-1, 2)
        ok = (np.abs(q[:, 0]) < self.half) & (np.abs(q[:, 1]) < self.half)
        if len(self._r2):
            dx = q[:, 0:1] - self._C[None, :, 0]
            dy = q[:, 1:2] - self._C[None, :, 1]
            ok &= np.all(dx * dx + dy * dy > self._r2, axis=1)
        if self._n_poly:
            E, A = self._E, self._A
            cr = E[None, :, 0] * (q[:, 1:2] - A[None, :, 1]) - E[None, :, 1] * (q[:, 0:1] - A[None, :, 0])
            inside = np.all(cr.reshape(-1, self._n_poly, 4) >= 0, axis=2)
            ok &= ~np.any(inside, axis=1)
        return ok

    def cast(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cast all sensor rays from room-frame points q (n, 2), assumed free.

        Returns distances (n, R) float64 capped at max_range, and surface ids (n, R) int
        (0..3 walls left/right/bottom/top, 4+i object i, -1 nothing within max_range).
        """
        q = np.asarray(q, dtype=np.float64).reshape(-1, 2)
        n = q.shape[0]
        dist = np.empty((n, len(self.ray_dirs)))
        sid = np.empty((n, len(self.ray_dirs)), dtype=np.int64)
        for a in range(0, n, self.chunk_size):
            b = min(n, a + self.chunk_size)
            dist[a:b], sid[a:b] = self._cast_chunk(q[a:b])
        return dist, sid

    def _cast_chunk(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        qx, qy = q[:, 0:1], q[:, 1:2]
        d = self.ray_dirs
        # walls (axis-aligned box, analytic)
        tx = (self._wx[None, :] - qx) * self._inv_dx[None, :]
        ty = (self._wy[None, :] - qy) * self._inv_dy[None, :]
        best = np.minimum(tx, ty)
        sid = np.where(tx <= ty, self._sid_x[None, :], self._sid_y[None, :])
        if self._n_poly:
            cqd = qx * d[None, :, 1] - qy * d[None, :, 0]                      # (n, R) cross(q, d)
            u = self._cAd[None] - cqd[:, :, None] * self._inv[None]             # (n, R, S)
            snum = self._cAE[None, :] - (qx * self._E[None, :, 1] - qy * self._E[None, :, 0])  # (n, S)
            s = snum[:, None, :] * self._inv[None]                              # (n, R, S)
            hit = (u >= 0.0) & (u <= 1.0) & (s >= 0.0)
            s = np.where(hit, s, np.inf)
            j = np.argmin(s, axis=2)
            sp = np.take_along_axis(s, j[:, :, None], axis=2)[:, :, 0]
            closer = sp < best
            best = np.where(closer, sp, best)
            sid = np.where(closer, self._edge_sid[j], sid)
        if len(self._r2):
            dx = qx - self._C[None, :, 0]
            dy = qy - self._C[None, :, 1]
            c = dx * dx + dy * dy - self._r2[None, :]                           # (n, K)
            qd = qx * d[None, :, 0] + qy * d[None, :, 1]                        # (n, R)
            bb = qd[:, :, None] - self._Cd.T[None]                              # (n, R, K) d.(q - C)
            disc = bb * bb - c[:, None, :]
            with np.errstate(invalid="ignore"):
                s = -bb - np.sqrt(disc)
            s = np.where((disc >= 0.0) & (s >= 0.0), s, np.inf)
            j = np.argmin(s, axis=2)
            sp = np.take_along_axis(s, j[:, :, None], axis=2)[:, :, 0]
            closer = sp < best
            best = np.where(closer, sp, best)
            sid = np.where(closer, self._circle_sid[j], sid)
        far = best > self.max_range
        best = np.where(far, self.max_range, best)
        sid = np.where(far, -1, sid)
        return best, sid

    def pymunk_cast(self, q: Sequence[float], direction: Sequence[float]) -> tuple[float, int]:
        """Reference ray cast with ``space.segment_query_first`` (slow; for tests and benchmarks)."""
        start = (float(q[0]), float(q[1]))
        end = (start[0] + self.max_range * float(direction[0]), start[1] + self.max_range * float(direction[1]))
        info = self.space.segment_query_first(start, end, 0.0, pymunk.ShapeFilter())
        if info is None or info.shape is None:
            return self.max_range, -1
        return float(info.alpha) * self.max_range, int(info.shape.surface_id)

    # -- sensing ----------------------------------------------------------------------------
    def sense(self, motor: np.ndarray, translation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        m = self.validate_motor(motor)
        n = m.shape[0]
        t = self.validate_translation(translation, n)
        q = self._fk(m) - t
        valid = self.is_free(q)
        out = np.full((n, self.sensation_size), np.nan, dtype=np.float32)
        if valid.any():
            dist, sid = self.cast(q[valid])
            if self.sensor == "distance":
                out[valid] = dist
            else:
                col = np.where(sid[:, :, None] >= 0, self.surface_colours[np.maximum(sid, 0)], 0.0)
                out[valid] = col.reshape(col.shape[0], -1)
            if self.sensor_noise > 0:
                span = self.max_range if self.sensor == "distance" else 1.0
                noisy = out[valid] + (self.sensor_noise * span) * self._noise_rng.standard_normal(
                    (int(valid.sum()), self.sensation_size))
                out[valid] = np.clip(noisy, 0.0, span)
        return out, valid

    def probe_grid(self) -> tuple[np.ndarray, np.ndarray]:
        """8 x 8 x 8 regular joint angles over [-pi, pi) (first joint slowest) and their tip positions.

        p is egocentric kinematics, defined for every probe state, although at some translations
        some of these states put the sensor outside the room or inside an object.
        """
        k = -math.pi + 2 * math.pi * np.arange(8) / 8
        grids = np.meshgrid(*([k] * self.n_motors), indexing="ij")
        m = np.stack([g.ravel() for g in grids], axis=1)
        return m, self._fk(m)
