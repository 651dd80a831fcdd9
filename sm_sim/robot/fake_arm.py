"""The stand-in arm's physics (pure): joints that take time to reach a target, and a scene that moves.

Used by the ``sm-fake-arm`` node; kept here so it is unit-tested without ROS.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from ..errors import SimConfigError
from ..seeding import streams
from ..worlds.base import World

SCENES = ("MM", "MMT", "MTM")


class ArmMotion:
    """Each joint moves from where it is to the target, arriving after ``duration`` seconds (a
    trajectory point's time_from_start, or the default move time): at constant speed, or with
    ``smooth`` as joint_trajectory_controller does for a point with zero velocity and acceleration
    (a rest-to-rest quintic: no velocity jump at either end)."""

    def __init__(self, start: np.ndarray, move_time: float) -> None:
        self.start = np.asarray(start, dtype=np.float64).copy()
        self.target = self.start.copy()
        self.t0 = 0.0
        self.duration = 0.0
        self.smooth = False
        self.move_time = float(move_time)

    def command(self, target: np.ndarray, now: float, duration: Optional[float] = None, smooth: bool = False) -> None:
        pos, _ = self.state(now)
        self.start = pos
        self.target = np.asarray(target, dtype=np.float64).copy()
        self.t0 = float(now)
        self.smooth = bool(smooth)
        self.duration = max(0.0, self.move_time if duration is None or duration <= 0 else float(duration))

    def hold(self, now: float) -> None:
        """Stop where the joints are now (a controller's hold)."""
        pos, _ = self.state(now)
        self.start = self.target = pos
        self.duration = 0.0

    def state(self, now: float) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities at time ``now`` (seconds)."""
        if self.duration <= 0 or now >= self.t0 + self.duration:
            return self.target.copy(), np.zeros_like(self.target)
        a = max(0.0, (now - self.t0) / self.duration)
        if self.smooth:
            s, ds = a ** 3 * (10 - 15 * a + 6 * a * a), 30 * a * a * (1 - a) ** 2
        else:
            s, ds = a, 1.0
        pos = self.start + s * (self.target - self.start)
        return pos, ds * (self.target - self.start) / self.duration

    def arrived(self, now: float) -> bool:
        return self.duration <= 0 or now >= self.t0 + self.duration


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
