"""The stand-in arm's physics (pure): joints that take time to reach a target, and a scene that moves.

Used by the ``sm-fake-arm`` node; kept here so it is unit-tested without ROS.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from ..errors import SimConfigError
from .motion import Quintic
from ..seeding import streams
from ..worlds.base import World

SCENES = ("MM", "MMT", "MTM")


class ArmMotion:
    """Each joint moves from where it is to the target, arriving after ``duration`` seconds (a
    trajectory point's time_from_start, or the default move time): at constant speed, or with
    ``smooth`` as joint_trajectory_controller does for a point with zero velocity and acceleration
    (a quintic from the joints' current position, velocity and acceleration: a new point while
    moving, a hold among them, is joined without a velocity jump, so a hold whose point lies
    behind a moving arm makes it come back, as on a real controller). Time runs at the speed
    scaling (scaled_joint_trajectory_controller: 0.5 doubles every move, 0 stops it)."""

    def __init__(self, start: np.ndarray, move_time: float) -> None:
        self.target = np.asarray(start, dtype=np.float64).copy()
        self.move_time = float(move_time)
        self._breaks = [(0.0, 0.0, 1.0)]   # (wall, controller time, scaling) from each change of scaling on
        self._seg: Optional[Quintic] = None
        self._linear: Optional[tuple[np.ndarray, float, float]] = None   # (start, t0, duration) in controller time
        self._t0 = 0.0

    @property
    def scaling(self) -> float:
        return self._breaks[-1][2]

    @property
    def t0(self) -> float:
        """When the current move started (the controller's time: the wall's at full speed)."""
        return self._t0

    @property
    def duration(self) -> float:
        """The current move's duration in the controller's time (0 when at rest)."""
        if self._seg is not None:
            return self._seg.duration
        return self._linear[2] if self._linear is not None else 0.0

    def set_scaling(self, value: float, now: float) -> None:
        self._breaks.append((float(now), self._ctl(now), min(max(float(value), 0.0), 1.0)))
        del self._breaks[:-64]

    def _ctl(self, now: float) -> float:
        """The controller's time at wall time ``now`` (any time, not only increasing ones)."""
        for wall, ctl, scaling in reversed(self._breaks):
            if now >= wall:
                return ctl + (now - wall) * scaling
        return float(now)

    def command(self, target: np.ndarray, now: float, duration: Optional[float] = None, smooth: bool = False) -> None:
        pos, vel, acc = self._state(now)
        t = self._ctl(now)
        self.target = np.asarray(target, dtype=np.float64).copy()
        d = max(0.0, self.move_time if duration is None or duration <= 0 else float(duration))
        self._seg, self._linear, self._t0 = None, None, t
        if d <= 0:
            return
        if smooth:
            self._seg = Quintic(pos, vel, acc, self.target, d)
        else:
            self._linear = (pos, t, d)

    def stop_now(self, now: float) -> None:
        """Stop where the joints are now, at once (what an emergency stop's brakes do)."""
        pos, _, _ = self._state(now)
        self.target, self._seg, self._linear = pos, None, None

    def _state(self, now: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = self._ctl(now)
        s = self.scaling
        zero = np.zeros_like(self.target)
        if self._seg is not None:
            pos, vel, acc = self._seg.at(t - self._t0)
            return pos, vel * s, acc * s * s
        if self._linear is not None:
            start, t0, d = self._linear
            a = (t - t0) / d
            if a < 1.0:
                return start + a * (self.target - start), (self.target - start) / d * s, zero
        return self.target.copy(), zero, zero

    def state(self, now: float) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities at time ``now`` (seconds)."""
        pos, vel, _ = self._state(now)
        return pos, vel

    def arrived(self, now: float) -> bool:
        t = self._ctl(now)
        if self._seg is not None:
            return t - self._t0 >= self._seg.duration
        if self._linear is not None:
            return t - self._linear[1] >= self._linear[2]
        return True


class SceneSchedule:
    """Translation of the scene (the room moves relative to the arm base) per received command.

    MM: never moves. MTM: moves before every command. MMT: moves before commands 0, 2B, 4B, ...
    (every B pairs), so both halves of a pair share one translation, as in the simulator.
    """

    def __init__(self, world: World, scene: str, seed: int, block_size: int = 100) -> None:
        if scene not in SCENES:
            raise SimConfigError("scene", scene, f"must be one of {', '.join(SCENES)}")
        if block_size < 1:
            raise SimConfigError("block_size", block_size, "must be a positive integer")
        self.world, self.scene, self.block = world, scene, int(block_size)
        self.rng = streams(seed).translation
        self.translation = np.zeros(2)

    def before_command(self, index: int) -> bool:
        """Move the scene as the regime says before command ``index``; True when it moved."""
        if self.scene == "MTM" or (self.scene == "MMT" and index % (2 * self.block) == 0):
            self.translation = self.world.sample_translation(self.rng, 1)[0]
            return True
        return False
