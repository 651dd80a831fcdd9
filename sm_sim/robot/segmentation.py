"""How the pairer cuts a stream of joint states into samples: one class per segmentation.

``commands`` (:class:`CommandSegmentation`): every command the arm receives is one sample, which
settles when the joints hold within tolerance of its target. ``stillness``
(:class:`StillnessSegmentation`): no command is read; every rest of the arm is one sample. Both use
the same hold test (:class:`HoldWindow`). A segmentation drives the pairer's sample (its phase,
its buffers); the pairer does the rest (clocks, readings, completion, pairs)."""
from __future__ import annotations

import math
from collections import deque
from typing import TYPE_CHECKING, Optional, Sequence

import numpy as np

from .readings import Sample

if TYPE_CHECKING:
    from .pairing import Pairer
    from .reading_buffer import ReadingBuffer


def wrap(a: np.ndarray) -> np.ndarray:
    """Angles to [-pi, pi): the shortest way round for a continuous joint."""
    return (a + math.pi) % (2 * math.pi) - math.pi


class HoldWindow:
    """The joint states of the last ``settle_ns`` of stamps, as (stamp, error, velocity): the arm
    holds when they span the window within tolerance and their speed is below the threshold."""

    def __init__(self, settle_ns: int) -> None:
        self.settle_ns = int(settle_ns)
        self._w: deque = deque()

    def clear(self) -> None:
        self._w.clear()

    def add(self, stamp: int, err: np.ndarray, vel: np.ndarray) -> bool:
        """Add one state; True once the window spans the hold time."""
        w = self._w
        w.append((stamp, err, vel))
        while len(w) > 2 and w[-1][0] - w[1][0] >= self.settle_ns:
            w.popleft()
        return w[-1][0] - w[0][0] >= self.settle_ns

    def mean_error(self) -> np.ndarray:
        return np.mean(np.stack([x[1] for x in self._w]), axis=0)

    def speed(self) -> Optional[np.ndarray]:
        """Per joint |velocity| over the window (:func:`hold_speed`)."""
        win = self._w
        return hold_speed([w[0] for w in win], np.stack([w[1] for w in win]), np.stack([w[2] for w in win]))

    def __len__(self) -> int:
        return len(self._w)


def hold_speed(stamps: Sequence[int], err: np.ndarray, vel: np.ndarray) -> Optional[np.ndarray]:
    """Per joint |velocity| over a hold window of states (rows; stamps in ns): the mean reported
    velocity, or where the latest state reports none, the least-squares slope of the positions
    (None: not known yet). Rows of one matrix or stacked rows: the same arithmetic, the same bits."""
    ok = np.isfinite(vel)
    count = ok.sum(axis=0)
    speed = np.abs(np.where(ok, vel, 0.0).sum(axis=0) / np.maximum(count, 1))
    need = ~np.isfinite(vel[-1])
    if need.any():
        if len(stamps) < 2:
            return None
        t = np.array(stamps, dtype=np.float64) * 1e-9
        t -= t.mean()
        denom = float(np.dot(t, t))
        if denom <= 0:
            return None
        e = err[:, need]
        speed[need] = np.abs(t @ (e - e.mean(axis=0)) / denom)
    return speed


class CommandSegmentation:
    """Every command is one sample: moving until the joints hold at its target, then waiting for
    its sensation."""

    def __init__(self, pairer: "Pairer") -> None:
        self.p = pairer

    def command(self, target: np.ndarray) -> None:
        p = self.p
        if p._phase != "idle":
            p._fail("preempted", "a new command arrived before this one " + (
                "settled; " + p._moving_detail() if p._phase == "moving" else
                f"got its {'sensation' if p._sample.sensation is None else 'ground truth'}"))
        p._sample = Sample(index=p.commands, target=target)
        p.commands += 1
        p._phase = "moving"
        p._command_arrival = p.now_ns
        p._scaled_ns, p._scaling_min = 0.0, p.scaling
        p._win.clear()
        p._last_issue = p._wait_issue = None
        p._closest = None
        p._not_before = 0
        # whatever arrived before the command cannot be this command's sensation
        p._sens.clear()
        p._gt.clear()

    def observe(self, stamp: int, pos: np.ndarray, vel: np.ndarray) -> None:
        p = self.p
        if p._phase != "moving":
            return
        err = p._error(pos, p._sample.target)
        ratio = float((np.abs(err) / p.tol).max())   # the method: np.max's wrapper costs as much
        if ratio > 1.0:
            p._win.clear()
            p._not_before = stamp
            p._prune(stamp)             # taken on the way: never this sample's
            p._note(ratio, err, None)
            return
        if not p._win.add(stamp, err, vel):
            return
        speed = p._win.speed()
        if speed is not None and bool((speed <= p.vthr).all()):
            self._settle(stamp)
            return
        p._note(ratio, err, speed)

    def _settle(self, stamp: int) -> None:
        self.settle(stamp)
        self.p._try_complete()

    def settle(self, stamp: int) -> None:
        """The sample settled at the joint state stamped ``stamp`` (its readings are taken next)."""
        p = self.p
        s = p._sample
        s.settled_stamp_ns = stamp
        s.motor = s.target.copy() if p.cfg.motor_state == "command" else s.target + p._win.mean_error()
        p._phase = "waiting"
        p._settled_arrival = p.now_ns
        p._win.clear()
        p._prune(stamp)                 # a sensation stamped before settling is never this sample's

    def wanted_idle(self, stamp: int) -> bool:
        return False                    # no sample without a command

    def reading_ok(self, buf: "ReadingBuffer", stamp: int, what: str) -> bool:
        return True

    def finished(self) -> None:
        p = self.p
        p._win.clear()
        p._sens.clear()
        p._gt.clear()


class StillnessSegmentation:
    """Every rest of the arm is one sample (commands are only counted): a rest begins when the
    joints stay within tolerance of one pose and still over the hold window; its sensation must be
    stamped before the arm leaves it."""

    def __init__(self, pairer: "Pairer") -> None:
        self.p = pairer
        self.anchor: Optional[np.ndarray] = None     # the pose the hold window is measured from
        self.resting = False            # the current hold was taken as a rest, and the arm is still there
        self.rest_pose: Optional[np.ndarray] = None
        self.rest_seen = 0              # stamp of the latest joint state still in the rest
        self.rest_end: Optional[int] = None   # stamp of the first joint state after the rest (None: resting)

    def command(self, target: np.ndarray) -> None:
        self.p.commands += 1

    def observe(self, stamp: int, pos: np.ndarray, vel: np.ndarray) -> None:
        """Find the rests in the joint states (the same hold test as a command's settling, with the
        hold's first pose in place of the target)."""
        p = self.p
        if self.resting:
            if np.all(np.abs(p._error(pos, self.rest_pose)) <= p.tol):
                self.rest_seen = stamp
                p._try_complete()        # a sensation waiting for this confirmation
                return
            self.resting = False         # it left the rest: a sensation from now on is not the rest's
            if p._phase == "waiting":
                self.rest_end = stamp
            self.anchor = None
        if self.anchor is None or np.any(np.abs(p._error(pos, self.anchor)) > p.tol):
            self._new_anchor(stamp, pos)
        if not p._win.add(stamp, p._error(pos, self.anchor), vel):
            return
        speed = p._win.speed()
        if speed is None or not bool(np.all(speed <= p.vthr)):
            return
        self._rest(stamp)

    def _new_anchor(self, stamp: int, pos: np.ndarray) -> None:
        p = self.p
        self.anchor = pos.copy()
        p._win.clear()
        p._not_before = stamp
        if p._phase == "waiting":
            p._try_complete()
        if p._phase != "waiting":
            p._prune(stamp)

    def _rest(self, stamp: int) -> None:
        """A rest: one sample; the one before it (whose rest has ended) gets no more time."""
        p = self.p
        if p._phase == "waiting":
            p._fail("moved", f"the arm left its rest (stamp {self.rest_end}) and came to rest again before a "
                             f"sensation stamped during the rest arrived")
        motor = self.anchor + p._win.mean_error()
        if p.continuous.any():
            motor = np.where(p.continuous, wrap(motor), motor)
        p._sample = Sample(index=p.rests, target=motor.copy(), motor=motor, settled_stamp_ns=stamp)
        p.rests += 1
        self.resting, self.rest_pose, self.rest_seen, self.rest_end = True, motor, stamp, None
        p._win.clear()
        p._phase = "waiting"
        p._settled_arrival = p.now_ns
        p._wait_issue = None
        p._prune(stamp)
        p._try_complete()

    def wanted_idle(self, stamp: int) -> bool:
        """Looking for the next rest: a reading from after the arm left this one may be its."""
        return not self.resting and stamp >= self.p._not_before

    def in_rest(self, stamp: int) -> Optional[bool]:
        """Was the arm still in the waiting sample's rest at ``stamp``? None: not known yet."""
        if stamp <= self.rest_seen:      # a joint state this late or later was still in the rest
            return True
        return None if self.rest_end is None else False

    def reading_ok(self, buf: "ReadingBuffer", stamp: int, what: str) -> bool:
        """Is the first reading stamped at or after ``stamp`` one taken during the rest? False while
        that is not known yet, or after failing the sample as moved."""
        first = buf.first_from(stamp)
        if first is None:
            return False
        inside = self.in_rest(first.stamp_ns)
        if inside is False:
            self.p._fail("moved", f"the first {what} after the rest began is stamped {first.stamp_ns}, after the "
                                  f"arm left the rest (stamp {self.rest_end})")
        return bool(inside)

    def finished(self) -> None:
        """The rest tracker goes on: keep what the next rest may take."""
        p = self.p
        self.rest_end = None
        if self.resting:
            p._sens.clear()
            p._gt.clear()
        else:
            p._prune(p._not_before)
