"""The mujoco_arm world's model as a robot with dynamics (pure, no ROS): the ``sm-mujoco-arm`` node
steps it in real time; kept here so its physics, interpolation and readings are unit-tested.

The arm follows a reference under its position actuators (gains, torque limits, damping, gravity):
it lags, overshoots, sags and settles. The reference comes from commands the way ros2_control's
controllers make it: a JointTrajectory is interpolated from the reference's current state through
its points (positions only: linear, as joint_trajectory_controller's spline with positions only;
positions and velocities: cubic; with accelerations too: quintic, what the bridge sends), then held; a forward command (Float64MultiArray) steps
the reference at once, as forward_position_controller does.
"""
from __future__ import annotations

from typing import Any, Callable, Optional, Sequence

import numpy as np

from ..errors import SimConfigError
from .mujoco_arm import MujocoArmWorld, build_mjcf


class TrajectoryReference:
    """The commanded joint positions and velocities over time (seconds), piecewise polynomial.

    Each segment runs from the reference's state when the trajectory arrived (or the previous point)
    to a point: positions only -> linear; positions and velocities -> cubic; positions, velocities
    and accelerations -> quintic (joint_trajectory_controller's splines). After the last point the
    reference holds it.
    """

    def __init__(self, start: np.ndarray) -> None:
        start = np.asarray(start, dtype=np.float64)
        self.t_end = 0.0
        self.hold = start.copy()
        self.segments: list[tuple[float, float, np.ndarray]] = []   # (t0, h, coefficients (6, n) in s)

    def command(self, now: float, points: Sequence[tuple]) -> None:
        """Replace what follows ``now`` by ``points`` = [(time_from_start, positions, velocities or None
        [, accelerations or None]), ...], times increasing; a first time of 0 steps the reference."""
        p0, v0, a0 = self.state(now, with_acceleration=True)
        n = p0.size
        t_prev, segments = 0.0, []
        for i, point in enumerate(points):
            tfs, pos, vel = point[0], point[1], point[2]
            acc = point[3] if len(point) > 3 else None
            tfs = float(tfs)
            if not np.isfinite(tfs) or tfs < t_prev or (i and tfs == t_prev):
                raise SimConfigError(f"points[{i}].time_from_start", tfs, "must increase from point to point")
            p1 = np.asarray(pos, dtype=np.float64)
            if p1.shape != (n,) or not np.all(np.isfinite(p1)):
                raise SimConfigError(f"points[{i}].positions", p1.tolist(), f"must be {n} finite values")
            v1 = _optional(f"points[{i}].velocities", vel, n)
            a1 = _optional(f"points[{i}].accelerations", acc, n)
            if tfs == 0.0:                                     # a step: jump there
                p0, v0, a0 = p1, np.zeros(n) if v1 is None else v1, np.zeros(n) if a1 is None else a1
                continue
            h = tfs - t_prev
            c = np.zeros((6, n))
            c[0] = p0
            if v1 is None:
                c[1] = p1 - p0
            elif a1 is None:
                c[1] = v0 * h
                c[2] = 3 * (p1 - p0) - 2 * v0 * h - v1 * h
                c[3] = 2 * (p0 - p1) + (v0 + v1) * h
            else:
                c[1], c[2] = v0 * h, 0.5 * a0 * h * h
                A = p1 - (p0 + v0 * h + 0.5 * a0 * h * h)
                B = (v1 - v0 - a0 * h) * h
                C = (a1 - a0) * h * h
                c[3], c[4], c[5] = 10 * A - 4 * B + 0.5 * C, -15 * A + 7 * B - C, 6 * A - 3 * B + 0.5 * C
            segments.append((now + t_prev, h, c))
            p0, v0, a0 = p1, np.zeros(n) if v1 is None else v1, np.zeros(n) if a1 is None else a1
            t_prev = tfs
        self.segments = segments
        self.hold = p0.copy()
        self.t_end = now + t_prev

    def state(self, t: float, with_acceleration: bool = False):
        """Reference positions and velocities (and accelerations) at time t."""
        for t0, h, c in self.segments:
            if t0 <= t < t0 + h:
                s = (t - t0) / h
                k = np.arange(6)
                pos = (s ** k) @ c
                vel = (k[1:] * s ** (k[1:] - 1)) @ c[1:] / h
                acc = (k[2:] * (k[2:] - 1) * s ** (k[2:] - 2)) @ c[2:] / (h * h)
                return (pos, vel, acc) if with_acceleration else (pos, vel)
        zero = np.zeros_like(self.hold)
        return (self.hold.copy(), zero, zero.copy()) if with_acceleration else (self.hold.copy(), zero)

    def end_time(self) -> float:
        return self.t_end


def _optional(name: str, value: Any, n: int) -> Optional[np.ndarray]:
    if value is None or len(value) == 0:
        return None
    v = np.asarray(value, dtype=np.float64)
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise SimConfigError(name, v.tolist(), f"must be empty or {n} finite values")
    return v


class MujocoArmRobot:
    """One MjData of a :class:`MujocoArmWorld`'s model, stepped under its position actuators.

    ``advance(t)`` integrates to simulated time t, the actuators tracking the reference (each
    actuator's ctrl is the reference position, clipped to its ctrlrange). ``set_translation``
    moves the room's mocap body; ``scan`` casts the world's rays from the tip in this data (room
    moved), giving exactly what ``world.sense(joint_positions, translation)`` gives.
    """

    def __init__(self, world: MujocoArmWorld, start: Optional[Sequence[float]] = None,
                 gravity_compensation: bool = False) -> None:
        self.world = world
        self.mj = world._mj
        self.model = self.mj.MjModel.from_xml_string(build_mjcf(world, gravity_compensation))
        self.data = self.mj.MjData(self.model)
        q0 = np.zeros(world.n_motors) if start is None else world.validate_motor(start)[0]
        self.data.qpos[:] = q0
        self.data.ctrl[:] = q0
        self.reference = TrajectoryReference(q0)
        self.room = self.model.body("room").mocapid[0]
        self.translation = np.zeros(2)
        self.dt = float(self.model.opt.timestep)
        self.mj.mj_forward(self.model, self.data)

    @property
    def time(self) -> float:
        return float(self.data.time)

    def command(self, now: float, points: Sequence[tuple]) -> None:
        """A trajectory (see :meth:`TrajectoryReference.command`) from simulated time ``now``."""
        for point in points:
            self.world.validate_motor(point[1])
        self.reference.command(now, points)

    def forward(self, now: float, positions: Sequence[float]) -> None:
        """A forward position command: the reference steps to ``positions`` at ``now``."""
        self.command(now, [(0.0, positions, None)])

    def set_translation(self, translation: Sequence[float]) -> None:
        t = self.world.validate_translation(translation, 1)[0]
        self.translation = t.copy()
        self.data.mocap_pos[self.room] = (t[0], t[1], 0.0)

    def advance(self, t: float, max_steps: int = 1_000_000) -> int:
        """Step the physics until simulated time reaches t (at most ``max_steps``); returns the steps."""
        mj, m, d = self.mj, self.model, self.data
        lo, hi = self.world.motor_low, self.world.motor_high
        n = 0
        while d.time + 0.5 * self.dt <= t and n < max_steps:
            ref, _ = self.reference.state(d.time)
            d.ctrl[:] = np.clip(ref, lo, hi)
            mj.mj_step(m, d)
            n += 1
        if n:
            mj.mj_kinematics(m, d)      # site and geom poses at the final qpos (mj_step leaves them one step behind)
        return n

    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        return self.data.qpos.copy(), self.data.qvel.copy()

    def tip(self) -> np.ndarray:
        """The tip's position in the base frame (measured, from MuJoCo's site)."""
        return self.data.site_xpos[self.world.tip_site] - self.world.base

    def scan(self) -> tuple[np.ndarray, bool]:
        """The rays' readings (float64, capped at max_range) and whether the tip is free."""
        w = self.world
        x = self.data.site_xpos[w.tip_site].copy()
        q = x - np.array([self.translation[0], self.translation[1], 0.0])
        if not bool(w.is_free(q)[0]):
            return np.full(w.n_rays, np.nan), False
        if w.ray_frame == "base":
            vec = np.ascontiguousarray(w.ray_dirs).reshape(-1)
        else:
            vec = np.ascontiguousarray(w.ray_dirs @ self.data.site_xmat[w.tip_site].reshape(3, 3).T).reshape(-1)
        dist = np.empty(w.n_rays)
        gid = np.empty(w.n_rays, dtype=np.int32)
        args = (self.model, self.data, x, vec, w._geomgroup, 1, -1, gid, dist)
        if w._multi_ray_normal:
            self.mj.mj_multiRay(*args, None, w.n_rays, w.max_range)
        else:
            self.mj.mj_multiRay(*args, w.n_rays, w.max_range)
        dist[(gid < 0) | (dist > w.max_range)] = w.max_range
        return dist, True


def settle_statistics(world: MujocoArmWorld, n_moves: int, move_time: float | Callable[[np.ndarray, np.ndarray], float],
                      tolerance: Sequence[float] | float, velocity_threshold: Sequence[float] | float, seed: int = 0,
                      horizon: float = 10.0, gravity_compensation: bool = False) -> dict:
    """Babble ``n_moves`` uniform targets, each a rest-to-rest quintic (one point, zero velocities and
    accelerations, as the bridge sends) of ``move_time`` s (or ``move_time(start, target)``), and
    measure per move the time from the command until every joint is within ``tolerance`` of the
    target and slower than ``velocity_threshold`` (inf if not within ``horizon``), its lag after the
    move's end, and the error then: what the bridge's settle settings must allow for this robot."""
    rng = np.random.default_rng(seed)
    robot = MujocoArmRobot(world, gravity_compensation=gravity_compensation)
    n = world.n_motors
    tol = np.broadcast_to(np.asarray(tolerance, dtype=np.float64), (n,))
    vthr = np.broadcast_to(np.asarray(velocity_threshold, dtype=np.float64), (n,))
    times, lags, errors = [], [], []
    start = np.zeros(n)
    for _ in range(n_moves):
        target = world.sample_motor(rng, 1)[0]
        duration = float(move_time(start, target) if callable(move_time) else move_time)
        t0 = robot.time
        robot.command(t0, [(duration, target, np.zeros(n), np.zeros(n))])
        settled = np.inf
        while robot.time < t0 + horizon:
            robot.advance(robot.time + robot.dt)
            q, v = robot.joint_state()
            if np.all(np.abs(q - target) <= tol) and np.all(np.abs(v) <= vthr):
                settled = robot.time - t0
                break
        times.append(settled)
        lags.append(settled - duration)
        errors.append(np.abs(robot.joint_state()[0] - target))
        start = target
    times = np.array(times)
    return {"settle_time": times, "lag": np.array(lags), "final_error": np.array(errors),
            "settled_fraction": float(np.isfinite(times).mean())}
