"""Is the arm doing what it is told? (pure, no ROS) The explorer's robot mode watches here.

* :class:`ControllerClock`: the controller's own time, which a speed slider stretches
  (scaled_joint_trajectory_controller runs at scaling x wall time; 0 stops it). Waits for a move
  (the explorer's acknowledgement timeout) run on it, so a low slider is slow, not a failure.
* :class:`MotionWatch`: after a command that asks for a real move, the measured pose must leave
  the start pose within the first half of the move (in controller time, plus the feedback's
  latency). An inactive controller, a protective stop or a stopped robot program drop commands
  while joint states go on: the arm does not move, and the explorer pauses (never resumes by
  itself).
"""
from __future__ import annotations

from typing import Optional, Sequence

import numpy as np

# wall seconds: a command's way to the arm and its joint states' way back through the bridge, beyond
# the bridge's own backlog (reported as lag.joint_states and taken off). A starved bridge read its
# joint states 0.6-1.3 s late beside training runs, which paused a healthy stand-in arm at 0.5 s
# without the lag; a real stop is still caught within about 2 s
FEEDBACK_LATENCY_S = 2.0
MAX_BACKLOG_S = 10.0        # a larger "lag" is taken for a clock that stepped, not a backlog: the watch still judges
MIN_STEP_TOLERANCES = 3.0   # a command moving every joint less than this many tolerances is not judged


class ControllerClock:
    """Seconds of the controller's time: wall time times the speed scaling (a fraction, 0..1)."""

    def __init__(self, now: float) -> None:
        self.wall = float(now)
        self.time = 0.0
        self.scaling = 1.0

    def advance(self, now: float) -> float:
        now = float(now)
        if now > self.wall:
            self.time += (now - self.wall) * self.scaling
            self.wall = now
        return self.time

    def set_scaling(self, value: float, now: float) -> None:
        self.advance(now)
        self.scaling = min(max(float(value), 0.0), 1.0)


class MotionWatch:
    """One command at a time: :meth:`sent` when it goes out, :meth:`observe` with every measured
    pose; '' while all is well, else why the arm is taken as not following commands."""

    def __init__(self, tolerance: Sequence[float] | float, names: Sequence[str]) -> None:
        self.tol = np.asarray(tolerance, dtype=np.float64)
        self.names = list(names)
        self._start: Optional[np.ndarray] = None
        self._sent_wall = self._sent_ctl = 0.0
        self._half = 0.0
        self._index = -1

    def sent(self, index: int, start: Optional[Sequence[float]], target: Sequence[float], duration: float,
             wall: float, controller_time: float) -> None:
        """Judge this command only when the start pose is known and the move is large enough."""
        self._start = None
        if start is None:
            return
        start = np.asarray(start, dtype=np.float64)
        if np.max(np.abs(np.asarray(target, np.float64) - start) / self.tol) < MIN_STEP_TOLERANCES:
            return
        self._start, self._index = start, int(index)
        self._sent_wall, self._sent_ctl, self._half = float(wall), float(controller_time), 0.5 * float(duration)

    def settled(self) -> None:
        """The bridge reported the command done: nothing more to watch."""
        self._start = None

    def observe(self, pose: Sequence[float], wall: float, controller_time: float, lag: float = 0.0) -> str:
        """``lag``: how many seconds old ``pose`` already was when the bridge reported it (its
        joint-state backlog): a pose measured before the move could start is no evidence."""
        if self._start is None:
            return ""
        moved = np.abs(np.asarray(pose, np.float64) - self._start) / self.tol
        if np.max(moved) >= 1.0:
            self._start = None       # it moves: the command is being executed
            return ""
        lag = min(max(0.0, float(lag)), MAX_BACKLOG_S)
        if wall - lag - self._sent_wall < FEEDBACK_LATENCY_S or controller_time - lag - self._sent_ctl < self._half:
            return ""
        j = int(np.argmax(moved))
        self._start = None
        return (f"the arm did not move after command {self._index}: {wall - self._sent_wall:.1f} s after it "
                f"(half its move, {self._half:.2f} s of controller time, was due) every joint is still within its "
                f"tolerance of the start ({self.names[j]} moved {moved[j] * self.tol[j]:.4f} rad): the controller "
                f"drops commands (inactive, a protective or emergency stop, the robot program stopped?)")
