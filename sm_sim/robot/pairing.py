"""Pair a real arm's own streams into transitions: the agent's side of the robot bridge.

Pure (no ROS): the bridge node (``sm-robot``) and the offline replay (``sm-replay --robot``) feed
it plain values (joint names, positions, header stamps, arrival times) and take transitions out.

Semantics, the same as the simulator's (:mod:`sm_sim.exploration`):

* every motor command the arm receives is one *sample*: the arm moves to it and *settles*
  (every configured joint within ``position_tolerance`` of the target and slower than
  ``velocity_threshold``, held for ``settle_time`` of joint-state header stamps), then the
  first sensation *stamped* at or after the settling stamp is its sensation (header stamps,
  never arrival order). With a ground-truth source, the first position stamped after settling
  too. A sample that does not settle within ``settle_timeout`` (arrival clock) or gets no
  sensation within ``sensation_timeout`` after settling fails, and the reason is counted;
* commands 2k and 2k+1 form transition k; a pair with a failed half is discarded and counted
  by the reason of its (first) failed half, never replaced or guessed;
* joint states and sensations that cannot be used (a configured joint missing, NaN, wrong
  size, stamps going backwards) are rejected and counted by reason; they change nothing else.

Clocks: ``arrival_ns`` (the bridge's receive time, or a bag's log time) drives the timeouts;
header ``stamp_ns`` values decide settling and which sensation belongs to a sample.
"""
from __future__ import annotations

import collections
from collections import Counter
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

from .config import RobotConfig

# Why a sample (one command) failed; a discarded pair is counted under its failed half's reason.
SAMPLE_FAILURES = ("timeout", "joint_missing", "invalid_joint_state", "sensation_missing", "invalid_reading",
                   "ground_truth_missing", "preempted")
# Why an input message was rejected (it changes nothing else).
MESSAGE_REJECTS = ("joint_missing", "invalid_joint_state", "stamp_backwards", "invalid_reading",
                   "invalid_ground_truth")
SENSATION_BUFFER = 512


@dataclass
class Sample:
    """One command's outcome: the settled motor state and what was sensed there, or why not."""
    index: int
    target: np.ndarray
    motor: Optional[np.ndarray] = None
    sensation: Optional[np.ndarray] = None
    ground_truth: Optional[np.ndarray] = None
    settled_stamp_ns: Optional[int] = None
    sensation_stamp_ns: Optional[int] = None
    failure: Optional[str] = None

    @property
    def ok(self) -> bool:
        return self.failure is None


@dataclass
class PairedTransition:
    m_t: np.ndarray
    s_t: np.ndarray
    m_t1: np.ndarray
    s_t1: np.ndarray
    p_t: Optional[np.ndarray] = None
    p_t1: Optional[np.ndarray] = None
    index: int = 0                   # transition k: commands 2k and 2k+1


@dataclass
class _Stamped:
    stamp_ns: int
    values: Optional[np.ndarray]     # None: an invalid reading (its stamp still counts)


def clean_ranges(ranges: Sequence[float], range_max: float, no_return: Optional[float] = None) -> np.ndarray:
    """LaserScan ranges as a sensation: +inf (no return, REP 117) becomes ``no_return`` (default the
    scan's ``range_max``), -inf (too close) becomes 0; NaN stays NaN (an erroneous reading)."""
    r = np.asarray(ranges, dtype=np.float32).copy()
    far = np.isposinf(r)
    if far.any():
        r[far] = np.float32(range_max if no_return is None else no_return)
    r[np.isneginf(r)] = 0.0
    return r


def image_sensation(height: int, width: int, encoding: str, step: int, data: bytes,
                    is_bigendian: int = 0) -> np.ndarray:
    """A sensor_msgs/Image as a flat float32 RGB sensation in [0, 1] (rgb8, bgr8, mono8, 32FC3).

    mono8 gives one value per pixel. Raises ValueError naming the field for anything else.
    """
    channels = {"rgb8": 3, "bgr8": 3, "mono8": 1, "32FC3": 3}
    if encoding not in channels:
        raise ValueError(f"encoding={encoding!r}: must be one of {', '.join(channels)}")
    if height <= 0 or width <= 0:
        raise ValueError(f"height x width={height}x{width}: must be positive")
    item = 4 if encoding == "32FC3" else 1
    row = width * channels[encoding] * item
    if step < row:
        raise ValueError(f"step={step}: a {encoding} row of width {width} needs {row} bytes")
    raw = bytes(data)
    if len(raw) != step * height:
        raise ValueError(f"data={len(raw)} bytes: expected step*height = {step * height}")
    rows = np.frombuffer(raw, dtype=np.uint8).reshape(height, step)[:, :row]
    if encoding == "32FC3":
        v = np.ascontiguousarray(rows).view(">f4" if is_bigendian else "<f4").astype(np.float32).reshape(-1)
    else:
        v = rows.astype(np.float32).reshape(-1) / np.float32(255.0)
        if encoding == "bgr8":
            v = v.reshape(-1, 3)[:, ::-1].reshape(-1)
    return np.ascontiguousarray(v, dtype=np.float32)


class Pairer:
    """State machine: command -> moving -> settled -> sensed (-> ground truth) -> sample; two samples -> transition."""

    def __init__(self, config: RobotConfig) -> None:
        self.cfg = config
        self.names = tuple(config.joint_names)
        self.tol = np.asarray(config.position_tolerance, dtype=np.float64)
        self.settle_ns = int(round(config.settle_time * 1e9))
        self.settle_timeout_ns = int(round(config.settle_timeout * 1e9))
        self.sensation_timeout_ns = int(round(config.sensation_timeout * 1e9))
        self.gt_dims = config.ground_truth.dims if config.ground_truth else 0
        self.now_ns = 0
        self.commands = 0                  # commands received
        self.samples_ok = 0
        self.attempted = 0                 # pairs completed (valid or discarded)
        self.discarded = 0
        self.failures: Counter[str] = Counter()      # per failed sample
        self.discards: Counter[str] = Counter()      # per discarded pair
        self.rejected: Counter[str] = Counter()      # per rejected message
        self.joint_states = 0
        self.sensations = 0
        self.last_sensation_arrival_ns: Optional[int] = None
        self._sample: Optional[Sample] = None
        self._phase = "idle"               # idle | moving | waiting
        self._command_arrival = 0
        self._settled_arrival = 0
        self._hold_start: Optional[int] = None
        self._hold: list[np.ndarray] = []
        self._last_issue: Optional[str] = None   # a rejection seen while moving (names a timeout)
        self._prev_js: Optional[tuple[int, np.ndarray]] = None
        self._js_stamp: Optional[int] = None
        self._sens: collections.deque[_Stamped] = collections.deque(maxlen=SENSATION_BUFFER)
        self._gt: collections.deque[_Stamped] = collections.deque(maxlen=SENSATION_BUFFER)
        self._sens_stamp: Optional[int] = None
        self._gt_stamp: Optional[int] = None
        self._first_half: Optional[Sample] = None
        self._out: list[PairedTransition] = []
        self.finished: list[Sample] = []   # samples finished since the last pop (for logging)

    # ------------------------------------------------------------------ counters
    @property
    def valid(self) -> int:
        return self.attempted - self.discarded

    @property
    def samples_done(self) -> int:
        """Commands finished (settled and sensed, or failed): the explorer's flow-control count."""
        return self.samples_ok + sum(self.failures.values())

    @property
    def busy(self) -> bool:
        return self._phase != "idle"

    def counters(self) -> dict[str, int]:
        out = {"commands": self.commands, "samples_done": self.samples_done, "samples_ok": self.samples_ok,
               "attempted": self.attempted, "valid": self.valid, "discarded": self.discarded,
               "joint_states": self.joint_states, "sensations": self.sensations,
               "rejected_messages": sum(self.rejected.values())}
        out.update({f"failed.{k}": self.failures[k] for k in SAMPLE_FAILURES})
        out.update({f"discarded.{k}": self.discards[k] for k in SAMPLE_FAILURES})
        out.update({f"rejected.{k}": self.rejected[k] for k in MESSAGE_REJECTS})
        return out

    def pop_transitions(self) -> list[PairedTransition]:
        out, self._out = self._out, []
        return out

    # ------------------------------------------------------------------ inputs
    def _clock(self, arrival_ns: int) -> None:
        self.now_ns = max(self.now_ns, int(arrival_ns))

    def command(self, target: Sequence[float], arrival_ns: int) -> None:
        """A motor command was sent to the arm (joint positions in the config's joint order)."""
        t = np.asarray(target, dtype=np.float64).reshape(-1)
        if t.size != len(self.names) or not np.all(np.isfinite(t)):
            raise ValueError(f"command={t.tolist()}: expected {len(self.names)} finite joint positions")
        self._clock(arrival_ns)
        if self._phase != "idle":
            self._fail("preempted")
        self._sample = Sample(index=self.commands, target=t)
        self.commands += 1
        self._phase = "moving"
        self._command_arrival = self.now_ns
        self._hold_start, self._hold, self._last_issue = None, [], None

    def joint_state(self, names: Sequence[str], positions: Sequence[float], velocities: Sequence[float],
                    stamp_ns: int, arrival_ns: int) -> Optional[str]:
        """One JointState, any joint order, extra joints ignored. Returns the rejection reason or None."""
        self._clock(arrival_ns)
        self.joint_states += 1
        reason = self._joint_state(list(names), positions, velocities, int(stamp_ns))
        if reason is not None:
            self.rejected[reason] += 1
            if self._phase == "moving" and reason in ("joint_missing", "invalid_joint_state"):
                self._last_issue = reason
        self.tick(self.now_ns)
        return reason

    def _joint_state(self, names: list, positions, velocities, stamp: int) -> Optional[str]:
        pos_all = np.asarray(positions, dtype=np.float64).reshape(-1)
        if len(names) != pos_all.size:
            return "invalid_joint_state"
        index = {n: i for i, n in enumerate(names)}
        try:
            idx = [index[n] for n in self.names]
        except KeyError:
            return "joint_missing"
        pos = pos_all[idx]
        if not np.all(np.isfinite(pos)):
            return "invalid_joint_state"
        if self._js_stamp is not None and stamp < self._js_stamp:
            return "stamp_backwards"
        vel_all = np.asarray(velocities, dtype=np.float64).reshape(-1)
        vel = None
        if vel_all.size == pos_all.size:
            vel = vel_all[idx]
            if not np.all(np.isfinite(vel)):
                return "invalid_joint_state"
        elif self._prev_js is not None and stamp > self._prev_js[0]:
            vel = (pos - self._prev_js[1]) / ((stamp - self._prev_js[0]) * 1e-9)
        self._js_stamp = stamp
        self._prev_js = (stamp, pos)
        if self._phase != "moving":
            return None
        target = self._sample.target
        still = vel is not None and bool(np.all(np.abs(vel) <= self.cfg.velocity_threshold))
        if bool(np.all(np.abs(pos - target) <= self.tol)) and still:
            if self._hold_start is None:
                self._hold_start = stamp
                self._hold = []
            self._hold.append(pos)
            if stamp - self._hold_start >= self.settle_ns:
                self._settle(stamp)
        else:
            self._hold_start, self._hold = None, []
        return None

    def _settle(self, stamp: int) -> None:
        s = self._sample
        s.settled_stamp_ns = stamp
        s.motor = (s.target.copy() if self.cfg.motor_state == "command"
                   else np.mean(np.stack(self._hold), axis=0))
        self._phase = "waiting"
        self._settled_arrival = self.now_ns
        self._try_complete()

    def sensation(self, values: Optional[np.ndarray], stamp_ns: int, arrival_ns: int) -> Optional[str]:
        """One sensation (already decoded to float32; None when it could not be decoded).
        Returns the rejection reason or None. An invalid reading keeps its stamp: when it is the
        first after settling, the sample fails (the next one is not taken instead)."""
        self._clock(arrival_ns)
        self.sensations += 1
        self.last_sensation_arrival_ns = self.now_ns
        stamp = int(stamp_ns)
        if self._sens_stamp is not None and stamp < self._sens_stamp:
            self.rejected["stamp_backwards"] += 1
            self.tick(self.now_ns)
            return "stamp_backwards"
        self._sens_stamp = stamp
        reason = None
        v = None if values is None else np.asarray(values, dtype=np.float32).reshape(-1)
        if v is None or v.size != self.cfg.sensation_size or not np.all(np.isfinite(v)):
            reason = "invalid_reading"
            self.rejected[reason] += 1
            v = None
        self._sens.append(_Stamped(stamp, v))
        self._try_complete()
        self.tick(self.now_ns)
        return reason

    def ground_truth(self, point: Optional[Sequence[float]], stamp_ns: int, arrival_ns: int) -> Optional[str]:
        """The sensor's true position (for evaluation only), paired like a sensation."""
        self._clock(arrival_ns)
        stamp = int(stamp_ns)
        if self._gt_stamp is not None and stamp < self._gt_stamp:
            self.rejected["stamp_backwards"] += 1
            return "stamp_backwards"
        self._gt_stamp = stamp
        reason = None
        p = None if point is None else np.asarray(point, dtype=np.float64).reshape(-1)[: self.gt_dims]
        if p is None or p.size != self.gt_dims or not np.all(np.isfinite(p)):
            reason = "invalid_ground_truth"
            self.rejected[reason] += 1
            p = None
        self._gt.append(_Stamped(stamp, p))
        self._try_complete()
        self.tick(self.now_ns)
        return reason

    def tick(self, arrival_ns: int) -> None:
        """Advance the arrival clock: discard a sample that has waited too long."""
        self._clock(arrival_ns)
        if self._phase == "moving" and self.now_ns - self._command_arrival > self.settle_timeout_ns:
            self._fail(self._last_issue or "timeout")
        elif self._phase == "waiting" and self.now_ns - self._settled_arrival > self.sensation_timeout_ns:
            s = self._sample
            self._fail("sensation_missing" if s.sensation is None else "ground_truth_missing")

    def end(self) -> None:
        """End of input (shutdown, end of a bag): a sample still in progress fails as a timeout."""
        if self._phase != "idle":
            self._fail(self._last_issue or "timeout" if self._phase == "moving" else
                       ("sensation_missing" if self._sample.sensation is None else "ground_truth_missing"))

    # ------------------------------------------------------------------ completion
    @staticmethod
    def _first_after(buf: collections.deque, stamp: int) -> Optional[_Stamped]:
        for item in buf:
            if item.stamp_ns >= stamp:
                return item
        return None

    def _try_complete(self) -> None:
        if self._phase != "waiting":
            return
        s = self._sample
        if s.sensation is None:
            hit = self._first_after(self._sens, s.settled_stamp_ns)
            if hit is None:
                return
            if hit.values is None:
                self._fail("invalid_reading")
                return
            s.sensation, s.sensation_stamp_ns = hit.values, hit.stamp_ns
        if self.gt_dims and s.ground_truth is None:
            hit = self._first_after(self._gt, s.settled_stamp_ns)
            if hit is None:
                return
            if hit.values is None:
                self._fail("ground_truth_missing")
                return
            s.ground_truth = hit.values
        self.samples_ok += 1
        self._finish()

    def _fail(self, reason: str) -> None:
        self._sample.failure = reason
        self.failures[reason] += 1
        self._finish()

    def _finish(self) -> None:
        s, self._sample = self._sample, None
        self._phase = "idle"
        self._hold_start, self._hold = None, []
        self.finished.append(s)
        if s.index % 2 == 0:
            self._first_half = s
            return
        first, self._first_half = self._first_half, None
        self.attempted += 1
        if first is None or first.index != s.index - 1 or not first.ok or not s.ok:
            self.discarded += 1
            reason = first.failure if first is not None and not first.ok else s.failure
            self.discards[reason or "timeout"] += 1
            return
        self._out.append(PairedTransition(first.motor.astype(np.float32), first.sensation,
                                          s.motor.astype(np.float32), s.sensation,
                                          first.ground_truth, s.ground_truth, index=s.index // 2))


class HeldOut:
    """Visited states held out of training, with their true positions: the evaluator's probe set."""

    def __init__(self, size: int) -> None:
        self.size = size
        self.motor: list[np.ndarray] = []
        self.position: list[np.ndarray] = []

    @property
    def full(self) -> bool:
        return len(self.motor) >= self.size

    def take(self, t) -> bool:
        """Keep transition ``t``'s two states; True when it is held out (not trained on)."""
        if self.full:
            return False
        self.motor += [t.m_t, t.m_t1]
        self.position += [t.p_t, t.p_t1]
        return True
