"""A redundant spatial arm in a 3-D room, modelled in MuJoCo and sensed by distance rays.

The model is MJCF generated here from the world's parameters and seed (``build_mjcf``); MuJoCo is
an optional dependency (``pip install 'sensorimotor-space[mujoco]'``) imported only when a world
is built, so the rest of sm_sim works without it.
"""
from __future__ import annotations

import math
import numbers
from typing import Any, Sequence

import numpy as np

from ..errors import SimConfigError, check_positive_float, check_positive_int
from ..seeding import streams
from .base import World

OBJECT_KINDS = ("box", "sphere", "cylinder")
RAY_FRAMES = ("base", "tip")
# Room surfaces in the order of their surface ids (objects follow as 6 + i).
SURFACE_NAMES = ("floor", "ceiling", "wall_x-", "wall_x+", "wall_y-", "wall_y+")
WALL_RGBA = {"floor": (0.55, 0.50, 0.45, 1), "ceiling": (0.90, 0.90, 0.92, 1), "wall_x-": (0.85, 0.25, 0.25, 1),
             "wall_x+": (0.25, 0.75, 0.30, 1), "wall_y-": (0.25, 0.35, 0.85, 1), "wall_y+": (0.90, 0.80, 0.20, 1)}
WALL_HALF_THICKNESS = 0.05
# Per joint (yaw, shoulder, elbow, wrist, further wrists): position-actuator stiffness kp (N m/rad),
# joint damping (N m s/rad), torque limit (N m); link masses (kg). A 1 m, ~5 kg arm, under-damped
# (about 0.4-0.7 of critical): stretched out, the shoulder sags 0.02 rad under gravity; a uniform
# babbling move over 0.8 s settles (0.01-0.04 rad, 0.05 rad/s) 0.2-0.5 s after its end.
ACTUATOR_KP = (500.0, 800.0, 400.0, 150.0, 100.0)
JOINT_DAMPING = (22.0, 35.0, 12.0, 2.3, 1.5)
TORQUE_LIMIT = (100.0, 150.0, 80.0, 30.0, 20.0)
LINK_MASS = (2.0, 1.5, 0.8, 0.5)
DEFAULT_PITCH_LIMITS = ((-math.pi / 2, math.pi / 2), (-2.6, 2.6), (-2.6, 2.6), (-2.6, 2.6))


def import_mujoco():
    """The ``mujoco`` module, or a clear ImportError naming the extra that installs it."""
    try:
        import mujoco
    except ImportError as exc:      # pragma: no cover - exercised by monkeypatching in the tests
        raise ImportError("the mujoco_arm world needs MuJoCo: pip install 'sensorimotor-space[mujoco]' "
                          f"(or pip install 'mujoco>=3.1'); import failed: {exc}") from exc
    return mujoco


def _check_range(name: str, value: Any) -> tuple:
    try:
        lo, hi = value
    except (TypeError, ValueError):
        raise SimConfigError(name, value, "must be a pair (low, high)") from None
    for v in (lo, hi):
        if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
            raise SimConfigError(name, value, "must be a pair of finite numbers")
    return float(lo), float(hi)


def fibonacci_directions(n: int) -> np.ndarray:
    """(n, 3) unit vectors spread evenly over the sphere (golden-angle spiral), deterministic."""
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = math.pi * (3.0 - math.sqrt(5.0)) * np.arange(n)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def _fmt(*xs: float) -> str:
    return " ".join(repr(float(x)) for x in xs)


class MujocoArmWorld(World):
    """A redundant spatial arm in a 3-D room (MuJoCo), sensing distances along a fan of rays.

    Geometry (room frame = MuJoCo world frame at zero translation: origin at the floor's centre,
    z up, metres):
    * A room of ``room_size`` (4, 4, 3) (x width, y depth, z height) bounded by a floor, a ceiling
      and four walls (boxes 0.1 thick outside the interior), all children of one mocap body
      ``room``: moving it moves the room as a body.
    * ``n_objects`` (3..8, uniform) objects: box, sphere or upright cylinder (kind uniform), each
      half-extent / radius / half-height uniform in ``object_size`` (0.1..0.4), yaw uniform,
      colour uniform, centre uniform so the object lies fully inside the room and, with
      ``clear_reach`` (default), its bounding sphere stays out of the sphere the tip can reach at
      zero translation (the centre is redrawn until it does), as the planar arm keeps its reach
      disk clear. ``objects=[{"kind", "center", "size", "yaw", "rgba"}, ...]`` replaces them.
    * The arm: its base at (0, 0, ``base_height``) (default half the room height) on a pedestal;
      joint1 turns about z (yaw, [-pi, pi]), joints 2.. pitch about the horizontal axis normal to
      the arm (positive lifts), links of ``segment_lengths`` (0.4, 0.35, 0.25) along the arm;
      limits shoulder [-pi/2, pi/2], elbow and wrists [-2.6, 2.6]. Four joints for a 3-D tip
      position: one redundant degree of freedom. With b_i = a_2 + .. + a_(i+1):
      p = Rz(a_1) (sum L_i cos b_i, 0, sum L_i sin b_i), the tip site in the base frame.
      Position actuators (kp, torque limits), joint damping, link masses and gravity make the
      model a robot for the dynamic node; this world samples it kinematically (qpos, no dynamics).
    * Translation: the room moves horizontally by t = (tx, ty), uniform over [-A, A]^2 with
      A = ``translation_amplitude``, the largest displacement (default the room width, as the
      planar arm: the paper's "maximal amplitude equal to its size"); the sensor is at
      q = base + p - (tx, ty, 0) in the room frame. Horizontal only: the exploration interface
      carries 2-D translations, and a room that rose or sank would push its floor through the
      pedestal.
    * Invalid: q on or outside the room's interior or inside / on an object.

    Sensor: ``n_rays`` (16) rays cast from the tip (``mujoco.mj_multiRay``) in the directions
    ``fibonacci_directions(n_rays)``, each reading the distance to the first room surface (the
    arm's own geoms are invisible to it), capped at ``max_range`` (default the room diagonal).
    ``ray_frame="base"`` (default): the directions are fixed in the base frame, as the paper's
    sensor keeps its orientation, so the sensation depends only on q. ``ray_frame="tip"``: the
    directions turn with the last link, so the redundant joints change the sensation too.
    """

    name = "mujoco_arm"
    sensation_kind = "distance"

    def __init__(self, seed: int, room_size: Sequence[float] = (4.0, 4.0, 3.0), base_height: float | None = None,
                 segment_lengths: Sequence[float] = (0.4, 0.35, 0.25), n_rays: int = 16, ray_frame: str = "base",
                 max_range: float | None = None, n_objects: tuple = (3, 8), object_size: tuple = (0.1, 0.4),
                 translation_amplitude: float | None = None, clear_reach: bool = True, probe_points: int = 6,
                 objects: Sequence[dict] | None = None):
        mujoco = import_mujoco()
        self.seed = int(seed)
        try:
            size = [float(x) for x in room_size]
        except (TypeError, ValueError):
            raise SimConfigError("room_size", room_size, "must be three positive numbers (x, y, z)") from None
        if len(size) != 3 or any(not math.isfinite(x) or x <= 0 for x in size):
            raise SimConfigError("room_size", room_size, "must be three positive numbers (x, y, z)")
        self.room_size = np.array(size)
        try:
            lengths = [float(x) for x in segment_lengths]
        except (TypeError, ValueError):
            raise SimConfigError("segment_lengths", segment_lengths, "must be a sequence of positive numbers") from None
        if len(lengths) < 3 or len(lengths) > len(DEFAULT_PITCH_LIMITS) or any(
                not math.isfinite(x) or x <= 0 for x in lengths):
            raise SimConfigError("segment_lengths", segment_lengths,
                                 f"must be 3 to {len(DEFAULT_PITCH_LIMITS)} positive numbers (a yaw joint plus "
                                 "one pitch joint per link: at least 4 joints, one more than the tip's 3-D position)")
        self.segment_lengths = np.array(lengths)
        self.reach = float(sum(lengths))
        if self.reach >= min(size) / 2.0:
            raise SimConfigError("segment_lengths", segment_lengths, f"reach {self.reach} must stay inside the room "
                                 f"(less than half of each side of room_size {size})")
        self.base_height = (size[2] / 2.0 if base_height is None else check_positive_float("base_height", base_height))
        if self.base_height - self.reach <= 0 or self.base_height + self.reach >= size[2]:
            raise SimConfigError("base_height", base_height, f"the tip (reach {self.reach}) must stay between the "
                                 f"floor and the ceiling at {size[2]}: need {self.reach} < base_height < "
                                 f"{size[2] - self.reach}")
        self.n_rays = check_positive_int("n_rays", n_rays)
        if ray_frame not in RAY_FRAMES:
            raise SimConfigError("ray_frame", ray_frame, f"must be one of {', '.join(RAY_FRAMES)}")
        self.ray_frame = ray_frame
        self.max_range = (float(np.linalg.norm(self.room_size)) if max_range is None
                          else check_positive_float("max_range", max_range))
        lo, hi = _check_range("n_objects", n_objects)
        if lo != int(lo) or hi != int(hi) or not 0 <= lo <= hi:
            raise SimConfigError("n_objects", n_objects, "must be integers 0 <= low <= high")
        self.n_objects_range = (int(lo), int(hi))
        self.object_size_range = _check_range("object_size", object_size)
        if not 0 < self.object_size_range[0] <= self.object_size_range[1]:
            raise SimConfigError("object_size", object_size, "must satisfy 0 < low <= high")
        if 2 * self.object_size_range[1] * math.sqrt(2.0) >= min(size):
            raise SimConfigError("object_size", object_size, f"must fit inside room_size={size}")
        self.translation_amplitude = (min(size[0], size[1]) if translation_amplitude is None
                                      else check_positive_float("translation_amplitude", translation_amplitude))
        if not isinstance(clear_reach, (bool, np.bool_)):
            raise SimConfigError("clear_reach", clear_reach, "must be true or false")
        self.clear_reach = bool(clear_reach)
        self.probe_points = check_positive_int("probe_points", probe_points)

        nj = 1 + len(lengths)
        self.joint_names = [f"joint{i + 1}" for i in range(nj)]
        limits = [(-math.pi, math.pi)] + list(DEFAULT_PITCH_LIMITS[:len(lengths)])
        self.motor_low = np.array([a for a, _ in limits])
        self.motor_high = np.array([b for _, b in limits])
        self.base = np.array([0.0, 0.0, self.base_height])
        self.ray_dirs = fibonacci_directions(self.n_rays)
        self.sensation_size = self.n_rays

        fixed = None if objects is None else self._check_objects(objects)
        self.objects = fixed if fixed is not None else self._draw_objects(streams(seed).world)
        self.mjcf = build_mjcf(self)
        self.model = mujoco.MjModel.from_xml_string(self.mjcf)
        self.data = mujoco.MjData(self.model)
        mujoco.mj_kinematics(self.model, self.data)          # room at zero translation, arm at qpos0
        self._mj = mujoco
        self._multi_ray_normal = "normal" in (mujoco.mj_multiRay.__doc__ or "")
        self._geomgroup = np.array([1, 0, 0, 0, 0, 0], dtype=np.uint8)   # group 0: the room; the arm is group 1
        self.tip_site = self.model.site("tip").id
        self.surface_geoms = np.array([self.model.geom(nm).id for nm in SURFACE_NAMES]
                                      + [self.model.geom(f"object{i}").id for i in range(len(self.objects))])
        self._sid_of_geom = np.full(self.model.ngeom + 1, -1, dtype=np.int64)   # index -1 -> nothing hit
        self._sid_of_geom[self.surface_geoms] = np.arange(len(self.surface_geoms))
        self._precompute_objects()

    # -- room -----------------------------------------------------------------------------
    def _check_objects(self, objects: Sequence[dict]) -> list[dict]:
        out = []
        for i, o in enumerate(objects):
            try:
                kind = o["kind"]
                center = [float(x) for x in o["center"]]
                sz = np.broadcast_to(np.asarray(o["size"], dtype=np.float64), (3,)).copy()
                yaw = float(o.get("yaw", 0.0))
                rgba = [float(c) for c in o.get("rgba", (0.5, 0.5, 0.5, 1.0))]
            except (KeyError, TypeError, ValueError):
                raise SimConfigError(f"objects[{i}]", o, "must be a dict with kind, center (x, y, z), size "
                                     "(one number or three half-extents) and optional yaw, rgba") from None
            if kind not in OBJECT_KINDS:
                raise SimConfigError(f"objects[{i}].kind", kind, f"must be one of {', '.join(OBJECT_KINDS)}")
            if len(center) != 3 or not all(math.isfinite(c) for c in center) or not math.isfinite(yaw):
                raise SimConfigError(f"objects[{i}].center", o["center"], "must be 3 finite numbers, yaw finite")
            if not np.all(np.isfinite(sz) & (sz > 0)):
                raise SimConfigError(f"objects[{i}].size", o["size"], "must be positive and finite")
            if len(rgba) != 4 or not all(0.0 <= c <= 1.0 for c in rgba):
                raise SimConfigError(f"objects[{i}].rgba", o.get("rgba"), "must be 4 values in [0, 1]")
            out.append(self._object(kind, center, sz, yaw, rgba))
        return out

    @staticmethod
    def _object(kind: str, center: Sequence[float], half: np.ndarray, yaw: float, rgba: Sequence[float]) -> dict:
        """The object's record: MuJoCo size (box: 3 half-extents, sphere: radius, cylinder: radius, half-height)."""
        if kind == "box":
            size = [float(half[0]), float(half[1]), float(half[2])]
        elif kind == "sphere":
            size = [float(half[0])]
        else:
            size = [float(half[0]), float(half[2])]
        return {"kind": kind, "center": [float(c) for c in center], "size": size, "yaw": float(yaw),
                "rgba": [float(c) for c in rgba]}

    @staticmethod
    def _extents(kind: str, size: Sequence[float]) -> tuple[float, float, float]:
        """(horizontal bounding radius about the centre, vertical half-extent, bounding-sphere radius)."""
        if kind == "box":
            rh, hz = math.hypot(size[0], size[1]), size[2]
        elif kind == "sphere":
            rh = hz = size[0]
        else:
            rh, hz = size[0], size[1]
        return rh, hz, math.hypot(rh, hz)

    def _draw_objects(self, rng: np.random.Generator) -> list[dict]:
        lo, hi = self.n_objects_range
        count = int(rng.integers(lo, hi + 1))
        W, D, H = self.room_size
        out = []
        for _ in range(count):
            kind = OBJECT_KINDS[int(rng.integers(0, len(OBJECT_KINDS)))]
            half = rng.uniform(*self.object_size_range, 3)
            yaw = float(rng.uniform(0.0, 2 * math.pi))
            rgba = list(rng.uniform(0.0, 1.0, 3)) + [1.0]
            obj = self._object(kind, (0.0, 0.0, 0.0), half, yaw, rgba)
            rh, hz, rb = self._extents(kind, obj["size"])
            for attempt in range(10_000):
                c = rng.uniform([-W / 2 + rh, -D / 2 + rh, hz], [W / 2 - rh, D / 2 - rh, H - hz])
                # clear_reach: redraw the centre until the bounding sphere clears the reach sphere
                if not self.clear_reach or np.linalg.norm(c - self.base) > self.reach + rb:
                    break
            else:
                raise SimConfigError("clear_reach", self.clear_reach, f"no place for a {kind} of size {obj['size']} "
                                     f"outside the reach sphere ({self.reach} m) in room_size={self.room_size.tolist()}")
            obj["center"] = [float(x) for x in c]
            out.append(obj)
        return out

    def _precompute_objects(self) -> None:
        o = self.objects
        self._obj_kind = np.array([OBJECT_KINDS.index(x["kind"]) for x in o], dtype=np.int64)
        self._obj_c = np.array([x["center"] for x in o]).reshape(-1, 3)
        self._obj_cos = np.cos([x["yaw"] for x in o])
        self._obj_sin = np.sin([x["yaw"] for x in o])
        half = np.zeros((len(o), 3))
        for i, x in enumerate(o):
            s = x["size"]
            half[i] = s if x["kind"] == "box" else ((s[0], s[0], s[0]) if x["kind"] == "sphere" else (s[0], s[0], s[1]))
        self._obj_half = half

    def params(self) -> dict:
        return {"room_size": self.room_size.tolist(), "base_height": self.base_height,
                "segment_lengths": self.segment_lengths.tolist(), "n_rays": self.n_rays, "ray_frame": self.ray_frame,
                "max_range": self.max_range, "n_objects": list(self.n_objects_range),
                "object_size": list(self.object_size_range), "translation_amplitude": self.translation_amplitude,
                "translation_range": [-self.translation_amplitude, self.translation_amplitude],
                "clear_reach": self.clear_reach, "probe_points": self.probe_points,
                "ray_directions": self.ray_dirs.tolist(), "surfaces": list(SURFACE_NAMES), "objects": self.objects,
                "mujoco_version": self._mj.__version__}

    # -- kinematics and sampling --------------------------------------------------------------
    def sample_motor(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """(n, n_joints) joint angles uniform within the joint limits (one float draw each)."""
        return self.motor_low + (self.motor_high - self.motor_low) * rng.random((n, self.n_motors))

    def sample_translation(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """(n, 2) horizontal room translations uniform over [-A, A]^2 (A the largest displacement)."""
        a = self.translation_amplitude
        return (2.0 * a) * rng.random((n, 2)) - a

    def _fk(self, m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tip position in the base frame (n, 3) and the pitch angle of the last link (n,), vectorised."""
        b = np.cumsum(m[:, 1:], axis=1)
        r = (self.segment_lengths * np.cos(b)).sum(axis=1)
        z = (self.segment_lengths * np.sin(b)).sum(axis=1)
        p = np.stack([r * np.cos(m[:, 0]), r * np.sin(m[:, 0]), z], axis=1)
        return p, b[:, -1]

    def sensor_position(self, motor: np.ndarray) -> np.ndarray:
        """Egocentric tip position p (n, 3) in the base frame (always defined)."""
        return self._fk(self.validate_motor(motor))[0]

    def tip_rotation(self, motor: np.ndarray) -> np.ndarray:
        """(n, 3, 3) orientation of the last link in the base frame: Rz(a_1) Ry(-b_last)."""
        m = self.validate_motor(motor)
        _, pitch = self._fk(m)
        return _tip_rotation(m[:, 0], pitch)

    def ray_directions(self, motor: np.ndarray) -> np.ndarray:
        """(n, R, 3) ray directions in the room frame: fixed (base) or turned by the last link (tip)."""
        m = self.validate_motor(motor)
        if self.ray_frame == "base":
            return np.broadcast_to(self.ray_dirs, (m.shape[0],) + self.ray_dirs.shape)
        return np.einsum("nij,rj->nri", self.tip_rotation(m), self.ray_dirs)

    # -- geometry queries (room frame) ----------------------------------------------------------
    def is_free(self, q: np.ndarray) -> np.ndarray:
        """(n,) True where room-frame point q is strictly inside the room and outside every object."""
        q = np.asarray(q, dtype=np.float64).reshape(-1, 3)
        W, D, H = self.room_size
        ok = (np.abs(q[:, 0]) < W / 2) & (np.abs(q[:, 1]) < D / 2) & (q[:, 2] > 0) & (q[:, 2] < H)
        if len(self.objects):
            d = q[:, None, :] - self._obj_c[None]                               # (n, K, 3)
            lx = self._obj_cos * d[..., 0] + self._obj_sin * d[..., 1]           # rotate by -yaw
            ly = -self._obj_sin * d[..., 0] + self._obj_cos * d[..., 1]
            lz = d[..., 2]
            hx, hy, hz = self._obj_half.T
            box = (np.abs(lx) <= hx) & (np.abs(ly) <= hy) & (np.abs(lz) <= hz)
            sph = lx * lx + ly * ly + lz * lz <= hx * hx
            cyl = (lx * lx + ly * ly <= hx * hx) & (np.abs(lz) <= hz)
            k = self._obj_kind
            inside = np.where(k == 0, box, np.where(k == 1, sph, cyl))
            ok &= ~inside.any(axis=1)
        return ok

    def cast(self, q: np.ndarray, dirs: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Cast the rays from room-frame points q (n, 3), one ``mj_multiRay`` per point, on one MjData.

        ``dirs``: (n, R, 3) directions (default the fixed fan). Returns distances (n, R) float64
        capped at max_range and surface ids (n, R) (0..5 floor, ceiling, walls x-, x+, y-, y+;
        6 + i object i; -1 nothing within max_range).
        """
        mj, model, data = self._mj, self.model, self.data
        q = np.ascontiguousarray(q, dtype=np.float64).reshape(-1, 3)
        n, R = q.shape[0], self.n_rays
        dist = np.empty((n, R))
        gid = np.empty((n, R), dtype=np.int32)
        fixed = dirs is None
        vec = np.ascontiguousarray(self.ray_dirs).reshape(-1)
        if not fixed:
            dirs = np.ascontiguousarray(dirs, dtype=np.float64).reshape(n, R * 3)
        group, cutoff = self._geomgroup, self.max_range
        ray = mj.mj_multiRay
        if self._multi_ray_normal:
            for i in range(n):
                ray(model, data, q[i], vec if fixed else dirs[i], group, 1, -1, gid[i], dist[i], None, R, cutoff)
        else:                                                  # MuJoCo 3.x: no normal argument
            for i in range(n):
                ray(model, data, q[i], vec if fixed else dirs[i], group, 1, -1, gid[i], dist[i], R, cutoff)
        far = (gid < 0) | (dist > self.max_range)
        dist[far] = self.max_range
        sid = self._sid_of_geom[np.where(far, -1, gid)]
        return dist, sid

    # -- sensing ----------------------------------------------------------------------------
    def sense(self, motor: np.ndarray, translation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        m = self.validate_motor(motor)
        n = m.shape[0]
        t = self.validate_translation(translation, n)
        p, _ = self._fk(m)
        q = self.base + p
        q[:, :2] -= t
        valid = self.is_free(q)
        out = np.full((n, self.sensation_size), np.nan, dtype=np.float32)
        if valid.any():
            dirs = None if self.ray_frame == "base" else self.ray_directions(m[valid])
            out[valid] = self.cast(q[valid], dirs)[0]
        return out, valid

    def naive_sense(self, motor: np.ndarray, translation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Reference per sample, for tests and benchmarks (slow): move the room's mocap body, set qpos,
        ``mj_forward``, read the tip site, test it against MuJoCo's geoms, one ``mj_ray`` per ray."""
        mj, model = self._mj, self.model
        m = self.validate_motor(motor)
        t = self.validate_translation(translation, m.shape[0])
        data = mj.MjData(model)
        room = model.body("room").mocapid[0]
        out = np.full((m.shape[0], self.sensation_size), np.nan, dtype=np.float32)
        valid = np.zeros(m.shape[0], dtype=bool)
        gid = np.zeros(1, dtype=np.int32)
        for i in range(m.shape[0]):
            data.qpos[:] = m[i]
            data.mocap_pos[room] = (t[i, 0], t[i, 1], 0.0)
            mj.mj_forward(model, data)
            tip = data.site_xpos[self.tip_site].copy()
            if not _free_in_model(model, data, self.surface_geoms, tip):
                continue
            valid[i] = True
            rot = data.site_xmat[self.tip_site].reshape(3, 3)
            for r, d in enumerate(self.ray_dirs):
                v = np.ascontiguousarray(d if self.ray_frame == "base" else rot @ d)
                x = mj.mj_ray(model, data, tip, v, self._geomgroup, 1, -1, gid)
                out[i, r] = self.max_range if x < 0 or x > self.max_range else x
        return out, valid

    def probe_grid(self) -> tuple[np.ndarray, np.ndarray]:
        """``probe_points`` per joint, regular (yaw: -pi + 2 pi k / K; others: cell centres within the
        limits), first joint slowest, and their tip positions p (K^n_joints states; 6^4 = 1296)."""
        K = self.probe_points
        axes = []
        for lo, hi in zip(self.motor_low, self.motor_high):
            if math.isclose(hi - lo, 2 * math.pi):
                axes.append(lo + (hi - lo) * np.arange(K) / K)
            else:
                axes.append(lo + (hi - lo) * (np.arange(K) + 0.5) / K)
        grids = np.meshgrid(*axes, indexing="ij")
        m = np.stack([g.ravel() for g in grids], axis=1)
        return m, self._fk(m)[0]


def _tip_rotation(yaw: np.ndarray, pitch: np.ndarray) -> np.ndarray:
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    z = np.zeros_like(yaw)
    # Rz(yaw) @ R_(-y)(pitch): the link's x axis is (cp cy, cp sy, sp)
    return np.stack([np.stack([cp * cy, -sy, -sp * cy], -1),
                     np.stack([cp * sy, cy, -sp * sy], -1),
                     np.stack([sp, z, cp], -1)], axis=-2)


def _free_in_model(model: Any, data: Any, surface_geoms: np.ndarray, x: np.ndarray) -> bool:
    """True where world point x is inside the room's interior (between the floor, ceiling and walls as
    MuJoCo placed them) and inside no object geom: a per-geom test in each geom's own frame."""
    import mujoco
    pos = {i: data.geom_xpos[g] for i, g in enumerate(surface_geoms[:6])}
    size = {i: model.geom_size[g] for i, g in enumerate(surface_geoms[:6])}
    if not (pos[0][2] + size[0][2] < x[2] < pos[1][2] - size[1][2]):
        return False
    if not (pos[2][0] + size[2][0] < x[0] < pos[3][0] - size[3][0]):
        return False
    if not (pos[4][1] + size[4][1] < x[1] < pos[5][1] - size[5][1]):
        return False
    for g in surface_geoms[6:]:
        local = data.geom_xmat[g].reshape(3, 3).T @ (x - data.geom_xpos[g])
        s = model.geom_size[g]
        kind = model.geom_type[g]
        if kind == mujoco.mjtGeom.mjGEOM_BOX:
            inside = np.all(np.abs(local) <= s)
        elif kind == mujoco.mjtGeom.mjGEOM_SPHERE:
            inside = local @ local <= s[0] ** 2
        else:
            inside = local[0] ** 2 + local[1] ** 2 <= s[0] ** 2 and abs(local[2]) <= s[1]
        if inside:
            return False
    return True


def build_mjcf(world: MujocoArmWorld, gravity_compensation: bool = False) -> str:
    """The world's MJCF: the room (one mocap body: floor, ceiling, walls, objects; geom group 0) and the
    arm on its pedestal (group 1, invisible to the rays), position actuators, gravity, no contacts
    (the room is the sensor's scenery: it may be moved through the arm, as in the planar world).
    ``gravity_compensation``: the arm's bodies are compensated (``gravcomp``): no sag."""
    gc = ' gravcomp="1"' if gravity_compensation else ""
    W, D, H = world.room_size
    w = WALL_HALF_THICKNESS
    room = [
        ("floor", (0, 0, -w), (W / 2 + 2 * w, D / 2 + 2 * w, w)),
        ("ceiling", (0, 0, H + w), (W / 2 + 2 * w, D / 2 + 2 * w, w)),
        ("wall_x-", (-W / 2 - w, 0, H / 2), (w, D / 2 + 2 * w, H / 2 + 2 * w)),
        ("wall_x+", (W / 2 + w, 0, H / 2), (w, D / 2 + 2 * w, H / 2 + 2 * w)),
        ("wall_y-", (0, -D / 2 - w, H / 2), (W / 2 + 2 * w, w, H / 2 + 2 * w)),
        ("wall_y+", (0, D / 2 + w, H / 2), (W / 2 + 2 * w, w, H / 2 + 2 * w)),
    ]
    geoms = [f'      <geom name="{nm}" type="box" pos="{_fmt(*pos)}" size="{_fmt(*sz)}" rgba="{_fmt(*WALL_RGBA[nm])}"/>'
             for nm, pos, sz in room]
    for i, o in enumerate(world.objects):
        geoms.append(f'      <geom name="object{i}" type="{o["kind"]}" pos="{_fmt(*o["center"])}" '
                     f'euler="0 0 {o["yaw"]!r}" size="{_fmt(*o["size"])}" rgba="{_fmt(*o["rgba"])}"/>')
    L = world.segment_lengths
    lo, hi = world.motor_low, world.motor_high
    indent = "    "
    arm = [f'{indent}<body name="base" pos="{_fmt(*world.base)}">',
           f'{indent}  <body name="link1"{gc}>',
           f'{indent}    <joint name="joint1" axis="0 0 1" range="{_fmt(lo[0], hi[0])}" damping="{JOINT_DAMPING[0]}"/>',
           f'{indent}    <geom name="turret" class="robot" type="cylinder" size="0.07 0.05" mass="1.0"/>']
    close = [f"{indent}  </body>", f"{indent}</body>"]
    depth = indent + "    "
    for i, length in enumerate(L):
        j = i + 1
        pos = "0 0 0" if i == 0 else f"{_fmt(L[i - 1])} 0 0"
        arm += [f'{depth}<body name="link{j + 1}" pos="{pos}"{gc}>',
                f'{depth}  <joint name="joint{j + 1}" axis="0 -1 0" range="{_fmt(lo[j], hi[j])}" '
                f'damping="{JOINT_DAMPING[min(j, 4)]}"/>',
                f'{depth}  <geom name="link{j + 1}" class="robot" type="capsule" fromto="0 0 0 {_fmt(length)} 0 0" '
                f'size="{0.045 - 0.008 * i:.3f}" mass="{LINK_MASS[min(i, 3)]}"/>']
        close.insert(0, f"{depth}</body>")
        depth += "  "
    arm.append(f'{depth}<site name="tip" pos="{_fmt(L[-1])} 0 0" size="0.025" rgba="1 1 1 1"/>')
    arm += close
    acts = [f'    <position name="{nm}" joint="{nm}" kp="{ACTUATOR_KP[min(j, 4)]}" ctrlrange="{_fmt(lo[j], hi[j])}" '
            f'forcerange="{_fmt(-TORQUE_LIMIT[min(j, 4)], TORQUE_LIMIT[min(j, 4)])}"/>'
            for j, nm in enumerate(world.joint_names)]
    return "\n".join([
        f'<mujoco model="sm_mujoco_arm_seed{world.seed}">',
        '  <compiler angle="radian" autolimits="true"/>',
        '  <option timestep="0.002" gravity="0 0 -9.81" integrator="implicitfast">',
        '    <flag contact="disable"/>',
        '  </option>',
        '  <default>',
        '    <joint type="hinge" armature="0.01"/>',
        '    <geom contype="0" conaffinity="0" group="0"/>',
        '    <default class="robot"><geom group="1" rgba="0.25 0.25 0.28 1"/></default>',
        '  </default>',
        '  <worldbody>',
        f'    <light name="sun" pos="0 0 {_fmt(H - 0.1)}" dir="0 0 -1" directional="true"/>',
        '    <body name="room" mocap="true">',
        *geoms,
        '    </body>',
        f'    <geom name="pedestal" class="robot" type="cylinder" fromto="0 0 0 0 0 {_fmt(world.base_height - 0.05)}" '
        'size="0.08"/>',
        *arm,
        '  </worldbody>',
        '  <actuator>',
        *acts,
        '  </actuator>',
        '</mujoco>',
        ""])
