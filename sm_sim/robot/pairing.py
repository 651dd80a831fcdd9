"""Pair a real arm's own streams into transitions: the agent's side of the robot bridge.

Pure (no ROS): the bridge node (``sm-robot``) and the offline replay (``sm-replay --robot``) feed
it plain values (joint names, positions, header stamps, arrival times) and take transitions out.

Semantics, the same as the simulator's (:mod:`sm_sim.exploration`):

* every motor command the arm receives is one *sample*: the arm moves to it and *settles*: every
  configured joint within ``position_tolerance`` of the target (the shortest angle for a
  ``continuous`` joint) for a hold window of ``settle_time`` of joint-state stamps, and still over
  that window: the mean of the reported velocities, or where a joint reports none (absent or
  non-finite, as joint_state_broadcaster sends on position-only hardware) the least-squares slope
  of its positions over the window, below its ``velocity_threshold``. One noisy sample does not
  reset the hold. Then the first sensation *stamped* at or after the settling stamp, and *arrived*
  after the command was sent, is its sensation; a sensation is used at most once. With a ground-
  truth source, the first position taken the same way. A sample that does not settle within
  ``settle_timeout`` (arrival clock) or gets no sensation within ``sensation_timeout`` after
  settling fails, and the reason is counted;
* commands 2k and 2k+1 form transition k; a pair with a failed half is discarded and counted
  by the reason of its (first) failed half, never replaced or guessed;
* ``segmentation: stillness`` (command-free: a teleoperation session, an arm driven by MoveIt, a
  bag without the command topic): no command is read; every *rest* of the arm is one sample. A rest
  begins when the joints have stayed within ``position_tolerance`` of one pose (the shortest angle
  for a ``continuous`` joint) and still (the same velocity test) over a hold window of
  ``settle_time``; its motor state is the mean of the positions over that window (``motor_state``
  must be ``measured``), its sensation the first one stamped at or after the rest began and at or
  before a joint state still in the rest (one stamped later waits for the next joint state; once
  one is outside the tolerance of the rest pose, the arm has left). A rest whose sensation is stamped after the
  arm moved on fails as ``moved``. Rests 2k and 2k+1 form transition k, as commands do;
  ``settle.timeout`` does not apply (an arm may move for as long as it likes);
* joint states may be split over several messages: the joints are merged when their stamps lie
  within ``joint_stamp_bound``; a message whose joints are never completed is ``joint_missing``;
* joint states and sensations that cannot be used (a configured joint missing, NaN, wrong size,
  stamps going backwards, zero stamps) are rejected and counted by reason; they change nothing else.

Clocks: ``arrival_ns`` (the bridge's receive time, or a bag's log time) drives the timeouts;
stamps (``header`` stamps, or the arrival time for a stream with ``stamp_source: arrival``) decide
settling and which sensation belongs to a sample. Each stream's latency (arrival minus stamp) is
watched (the minimum over the last 10 s): when the sensation's and the joint states' differ by
more than ``max_skew`` their clocks
disagree, and a sample fails as ``clock_skew`` instead of pairing a reading from another pose; a
latency that drifts by more than ``latency_drift`` gives a warning (:attr:`Pairer.warnings`).

Memory: sensations are buffered only while a sample can still use them (arrived after its command,
stamped after its last unsettled joint state), within ``sensation_buffer_bytes``; an image stays
as its raw bytes (:class:`RawImage`) and is decoded only when it is paired.
"""
from __future__ import annotations

import collections
import math
from collections import Counter
from typing import Optional, Sequence

import numpy as np

from .clock_watch import LatencyWatch
from .config import RobotConfig
from .joint_merge import JointMerger
from .reading_buffer import ReadingBuffer
from .segmentation import CommandSegmentation, HoldWindow, StillnessSegmentation, wrap
from .failures import FIXES, MESSAGE_REJECTS, SAMPLE_FAILURES  # noqa: F401 - the pairer's words, re-exported
from .readings import (HeldOut, PairedTransition, RawImage, Sample, SensationValue, Stamped,  # noqa: F401
                       clean_ranges, image_sensation, resize_image)  # re-exported: the bridge's imports

SENSATION_BUFFER = 512
FINISHED_KEPT = 64          # finished samples kept for the bridge's log until it takes them
class Pairer:
    """State machine: command -> moving -> settled -> sensed (-> ground truth) -> sample; two samples -> transition."""

    def __init__(self, config: RobotConfig) -> None:
        self.cfg = config
        self.names = tuple(config.joint_names)
        n = len(self.names)
        self.tol = np.asarray(config.position_tolerance, dtype=np.float64)
        self.vthr = np.broadcast_to(np.asarray(config.velocity_threshold, dtype=np.float64), (n,)).copy()
        cont = tuple(config.continuous) or (False,) * n
        self.continuous = np.array(cont, dtype=bool)
        self._any_continuous = bool(self.continuous.any())
        self.settle_ns = int(round(config.settle_time * 1e9))
        self.settle_timeout_ns = int(round(config.settle_timeout * 1e9))
        self.sensation_timeout_ns = int(round(config.sensation_timeout * 1e9))
        self.bound_ns = int(round(config.joint_stamp_bound * 1e9))
        self.latency_ns = int(round(config.sensation_latency * 1e9))
        self.max_skew_ns = int(round(config.max_skew * 1e9))
        self.max_latency_ns = int(round(config.max_latency * 1e9))
        # the speed slider (ur_robot_driver's speed scaling): the controller's own time runs at
        # scaling x wall time, and so does the settle timeout's (0: paused, it never times out)
        self.scaling = 1.0
        self._scaled_ns = 0.0                # settle time elapsed since the command, in controller time
        self._scaling_min = 1.0              # the lowest scaling seen during the current move
        self.drift_ns = int(round(config.latency_drift * 1e9))
        self.buffer_bytes = int(config.sensation_buffer_bytes)
        self.gt_dims = config.ground_truth.dims if config.ground_truth else 0
        self.gt_arrival = bool(config.ground_truth and config.ground_truth.stamp_source == "arrival")
        self.now_ns = 0
        self.commands = 0                  # commands received (ignored with segmentation: stillness)
        self.rests = 0                     # rests detected (segmentation: stillness): one sample each
        self.samples_ok = 0
        self.attempted = 0                 # pairs completed (valid or discarded)
        self.discarded = 0
        self.failures: Counter[str] = Counter()      # per failed sample
        self.discards: Counter[str] = Counter()      # per discarded pair
        self.rejected: Counter[str] = Counter()      # per rejected message
        self.joint_states = 0
        self.foreign_joint_states = 0      # JointStates naming none of the configured joints (ignored)
        self.sensations = 0
        self.dropped_sensations = 0        # buffered, then dropped: the buffer's bound
        self.consecutive_failures = 0      # samples failed since the last good one
        self.recent_failures: Counter[str] = Counter()   # their reasons
        self.last_failure: Optional[Sample] = None
        self.last_sensation_arrival_ns: Optional[int] = None
        self.warnings: collections.deque[str] = collections.deque(maxlen=FINISHED_KEPT)  # for the bridge's log
        self.latency = {"joint_states": LatencyWatch(), "sensation": LatencyWatch(), "ground_truth": LatencyWatch()}
        self.pose: Optional[np.ndarray] = None       # the latest merged joint positions (config order)
        # the last two merged joint states (stamp, positions, velocities): ``velocity`` is made from
        # them when read (the bridge's status), not at every joint state
        self._last_obs: Optional[tuple[int, np.ndarray, np.ndarray]] = None
        self._prev_obs: Optional[tuple[int, np.ndarray, np.ndarray]] = None
        self._sample: Optional[Sample] = None
        self._phase = "idle"               # idle | moving | waiting
        self._command_arrival = 0
        self._settled_arrival = 0
        self._win = HoldWindow(self.settle_ns)
        self._not_before = 0               # stamp of the last joint state outside the hold
        self._last_issue: Optional[str] = None   # a rejection seen while moving (names a timeout)
        self._wait_issue: Optional[str] = None   # one seen while waiting for a sensation
        self._closest: Optional[tuple[float, np.ndarray, Optional[np.ndarray]]] = None
        self._joints = JointMerger(self.names, self.bound_ns, config.joint_stamp_source == "header")
        self._sens = ReadingBuffer(SENSATION_BUFFER, self.buffer_bytes)
        self._gt = ReadingBuffer(SENSATION_BUFFER)
        self._sens_stamp: Optional[int] = None
        self._gt_stamp: Optional[int] = None
        self._first_half: Optional[Sample] = None
        self._out: list[PairedTransition] = []
        # samples finished since the reader last cleared it (for logging); bounded, so a reader that
        # never clears it (the offline pairing) does not keep every sample's sensation alive
        self.finished: collections.deque[Sample] = collections.deque(maxlen=FINISHED_KEPT)
        # one segmentation cuts the joint states into samples (the rest tracker runs beside the
        # sample that waits for its sensation)
        self.stillness = config.segmentation == "stillness"
        self.segmentation = StillnessSegmentation(self) if self.stillness else CommandSegmentation(self)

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

    @property
    def buffered_bytes(self) -> int:
        return self._sens.bytes

    def counters(self) -> dict[str, int]:
        out = {"commands": self.commands, "rests": self.rests, "samples_done": self.samples_done, "samples_ok": self.samples_ok,
               "attempted": self.attempted, "valid": self.valid, "discarded": self.discarded,
               "joint_states": self.joint_states, "foreign_joint_states": self.foreign_joint_states,
               "sensations": self.sensations,
               "rejected_messages": sum(self.rejected.values()), "consecutive_failures": self.consecutive_failures,
               "dropped_sensations": self.dropped_sensations, "buffered_sensation_bytes": self._sens.bytes}
        out.update({f"failed.{k}": self.failures[k] for k in SAMPLE_FAILURES})
        out.update({f"discarded.{k}": self.discards[k] for k in SAMPLE_FAILURES})
        out.update({f"rejected.{k}": self.rejected[k] for k in MESSAGE_REJECTS})
        return out

    def skew_ns(self, stream: str = "sensation") -> Optional[int]:
        """How much later a stream's stamps are than the joint states' clock would put them (ns;
        positive: its clock runs behind), from the two latencies; None until both are known. The
        joint states' side is the least latency ever seen: a starved bridge reads that reliable
        stream late for longer than the window, and the backlog must not look like a sensor clock
        ahead (a joint clock stepping behind is then not seen here; the drift warning names it)."""
        a, b = self.latency[stream].latency_ns, self.latency["joint_states"].floor
        return None if a is None or b is None else a - b

    def diagnosis(self) -> str:
        """Why the recent samples failed, what was seen, and what to change: for a run that stops."""
        if not self.recent_failures:
            return "no sample has failed"
        reason, count = self.recent_failures.most_common(1)[0]
        seen = {k: v for k, v in self.rejected.items() if v}
        parts = [f"{self.consecutive_failures} samples in a row failed, {count} of them as {reason}"]
        if self.last_failure is not None and self.last_failure.detail:
            parts.append(self.last_failure.detail)
        if seen:
            parts.append("rejected messages: " + ", ".join(f"{k} {v}" for k, v in sorted(seen.items())))
        parts.append(f"joint states {self.joint_states}, sensations {self.sensations}")
        return "; ".join(parts) + ". Fix: " + FIXES.get(reason, "see README, 'Connect your arm'")

    def pop_transitions(self) -> list[PairedTransition]:
        out, self._out = self._out, []
        return out

    # ------------------------------------------------------------------ inputs
    def _clock(self, arrival_ns: int) -> None:
        now = max(self.now_ns, int(arrival_ns))
        if self._phase == "moving":
            self._scaled_ns += (now - self.now_ns) * self.scaling
        self.now_ns = now

    def speed_scaling(self, value: float, arrival_ns: int) -> None:
        """The speed slider's latest value (a fraction, 0..1): moves and the settle timeout stretch by it."""
        self._clock(arrival_ns)
        self.scaling = min(max(float(value), 0.0), 1.0)
        if self._phase == "moving":
            self._scaling_min = min(self._scaling_min, self.scaling)

    def command(self, target: Sequence[float], arrival_ns: int) -> None:
        """A motor command was sent to the arm (joint positions in the config's joint order). With
        ``segmentation: stillness`` it is only counted: the rests make the samples."""
        t = np.asarray(target, dtype=np.float64).reshape(-1)
        if t.size != len(self.names) or not np.all(np.isfinite(t)):
            raise ValueError(f"command={t.tolist()}: expected {len(self.names)} finite joint positions")
        self._clock(arrival_ns)
        self.segmentation.command(t)

    def joint_state(self, names: Sequence[str], positions: Sequence[float], velocities: Sequence[float],
                    stamp_ns: int, arrival_ns: int, queued_ns: int = 0) -> Optional[str]:
        """One JointState, any joint order, extra joints ignored, the configured joints possibly
        split over several messages. Returns the reason of a rejection it counted, or None.
        ``queued_ns``: how long it waited in this process after the middleware received it (a
        starved bridge's backlog): not latency, so kept out of the latency and skew estimates."""
        self._clock(arrival_ns)
        self.joint_states += 1
        stamp = self.now_ns if self.cfg.joint_stamp_source == "arrival" else int(stamp_ns)
        merged = self._joints.add(names, positions, velocities, stamp, int(stamp_ns))
        if merged.accepted:
            self.latency["joint_states"].add(self.now_ns - max(0, int(queued_ns)), stamp)
            self._check_drift("joint_states")
        if self._joints.expired:         # older split messages that were never completed
            self.rejected["joint_missing"] += self._joints.expired
            if self._phase == "moving":
                self._last_issue = "joint_missing"
        reason = merged.reason
        if merged.foreign:
            self.foreign_joint_states += 1
        if reason is not None:
            self.rejected[reason] += 1
            if self._phase == "moving" and reason in ("joint_missing", "invalid_joint_state", "zero_stamp"):
                self._last_issue = reason
        elif self._joints.expired:
            reason = "joint_missing"
        if merged.positions is not None:
            self._observe(stamp, merged.positions, merged.velocities)
        self._timeouts()
        return reason

    def _observe(self, stamp: int, pos: np.ndarray, vel: np.ndarray) -> None:
        self.pose = pos
        self._prev_obs, self._last_obs = self._last_obs, (stamp, pos, vel)
        self.segmentation.observe(stamp, pos, vel)

    @property
    def velocity(self) -> Optional[np.ndarray]:
        """The latest merged joint velocities (config order); where a joint reports none, the
        finite difference of its last two positions (0 before there are two)."""
        if self._last_obs is None:
            return None
        stamp, pos, vel = self._last_obs
        prev = self._prev_obs
        diff = (pos - prev[1]) / ((stamp - prev[0]) * 1e-9) if prev is not None and stamp > prev[0] else np.zeros_like(pos)
        return np.where(np.isfinite(vel), vel, diff)

    def _error(self, pos: np.ndarray, ref: np.ndarray) -> np.ndarray:
        err = pos - ref
        if self._any_continuous:
            err = np.where(self.continuous, wrap(err), err)
        return err

    def _prune(self, stamp: int) -> None:
        """Drop the buffered readings stamped before ``stamp``: no sample can take them."""
        self._sens.drop_before(stamp)
        self._gt.drop_before(stamp)

    def _note(self, ratio: float, err: np.ndarray, speed: Optional[np.ndarray]) -> None:
        """Keep the closest the arm came to settling, to name it when the sample times out."""
        key = (ratio if ratio > 1.0 else 0.0, float(np.max(speed / self.vthr)) if speed is not None else math.inf)
        if self._closest is None or key < self._closest[0]:
            self._closest = (key, err, speed)

    def sensation(self, values: SensationValue, stamp_ns: int, arrival_ns: int, queued_ns: int = 0) -> Optional[str]:
        """One sensation: float32 values, a :class:`RawImage` (decoded when paired), or None when it
        could not be decoded. Returns the rejection reason or None. An invalid reading keeps its
        stamp: when it is the first after settling, the sample fails (the next one is not taken)."""
        self._clock(arrival_ns)
        self.sensations += 1
        self.last_sensation_arrival_ns = self.now_ns
        arrival = self.cfg.sensation_stamp_source == "arrival"
        if not arrival and int(stamp_ns) == 0:
            self.rejected["zero_stamp"] += 1
            if self._phase == "waiting":
                self._wait_issue = "zero_stamp"
            self._timeouts()
            return "zero_stamp"
        stamp = self.now_ns if arrival else int(stamp_ns) - self.latency_ns
        if self._sens_stamp is not None and stamp < self._sens_stamp:
            self.rejected["stamp_backwards"] += 1
            self._timeouts()
            return "stamp_backwards"
        self._sens_stamp = stamp
        self.latency["sensation"].add(self.now_ns - max(0, int(queued_ns)), stamp)
        self._check_drift("sensation")
        reason = None
        v: SensationValue = values
        if v is not None and not isinstance(v, RawImage):
            v = np.asarray(v, dtype=np.float32).reshape(-1)
            if v.size != self.cfg.sensation_size or not np.isfinite(v).all():
                v = None
        if v is None:
            reason = "invalid_reading"
            self.rejected[reason] += 1
        if self._wanted(stamp):
            self.dropped_sensations += self._sens.append(Stamped(stamp, v, v.nbytes if v is not None else 0))
        self._try_complete()
        self._timeouts()
        return reason

    def _wanted(self, stamp: int) -> bool:
        """Could a reading stamped ``stamp`` be the current sample's? (Else it is not kept.)"""
        if self._phase == "moving":
            return stamp >= self._not_before
        if self._phase == "waiting":
            return stamp >= self._sample.settled_stamp_ns
        return self.segmentation.wanted_idle(stamp)

    def ground_truth(self, point: Optional[Sequence[float]], stamp_ns: int, arrival_ns: int,
                     queued_ns: int = 0) -> Optional[str]:
        """The sensor's true position (for evaluation only), paired like a sensation."""
        self._clock(arrival_ns)
        if not self.gt_arrival and int(stamp_ns) == 0:
            self.rejected["zero_stamp"] += 1
            return "zero_stamp"
        stamp = self.now_ns if self.gt_arrival else int(stamp_ns)
        if self._gt_stamp is not None and stamp < self._gt_stamp:
            self.rejected["stamp_backwards"] += 1
            return "stamp_backwards"
        self._gt_stamp = stamp
        self.latency["ground_truth"].add(self.now_ns - max(0, int(queued_ns)), stamp)
        reason = None
        p = None if point is None else np.asarray(point, dtype=np.float64).reshape(-1)[: self.gt_dims]
        if p is None or p.size != self.gt_dims or not np.isfinite(p).all():
            reason = "invalid_ground_truth"
            self.rejected[reason] += 1
            p = None
        if self._wanted(stamp):
            self._gt.append(Stamped(stamp, p))
        self._try_complete()
        self._timeouts()
        return reason

    def _check_drift(self, stream: str) -> None:
        w = self.latency[stream]
        d = w.drift_ns()
        if d is not None and abs(d) > self.drift_ns:
            self.warnings.append(self.drift_text(stream, d, w.latency_ns))
            w.baseline = w.latency_ns

    def drift_text(self, stream: str, drift_ns: int, latency_ns: int) -> str:
        return (f"{stream} latency (arrival - stamp) drifted by {drift_ns * 1e-9:+.3f} s to "
                f"{latency_ns * 1e-9:.3f} s: a clock is stepping or drifting "
                f"(clock.latency_drift={self.cfg.latency_drift:g} s)")

    def _skewed(self, stream: str) -> tuple[str, str]:
        """('', '') when the stream's stamps can be trusted against the joint states', else (the
        failure, why): :func:`skew_verdict` on the watches as they stand."""
        return skew_verdict(self, stream, self.latency[stream].latency_ns, self.latency["joint_states"].floor)

    def tick(self, arrival_ns: int) -> None:
        """Advance the arrival clock: discard a sample that has waited too long."""
        self._clock(arrival_ns)
        self._timeouts()

    def _timeouts(self) -> None:
        """Discard a sample that has waited too long by the clock as it stands (what tick does
        after each message, whose arrival already advanced the clock)."""
        if self._phase == "moving" and self._scaled_ns > self.settle_timeout_ns:
            self._fail(self._last_issue or "timeout", self._moving_detail())
        elif self._phase == "waiting" and self.now_ns - self._settled_arrival > self.sensation_timeout_ns:
            self._fail_waiting()

    def _moving_detail(self) -> str:
        c = self._closest
        if c is None:
            return (f"no usable joint state within settle.timeout={self.cfg.settle_timeout:g} s "
                    f"(last rejection: {self._last_issue or 'none'})" + self._scaling_note())
        _, err, speed = c
        j = int(np.argmax(np.abs(err) / self.tol))
        text = (f"closest approach: {self.names[j]} {abs(err[j]):.4g} rad from the target "
                f"(settle.position_tolerance {self.tol[j]:g})")
        if speed is not None:
            k = int(np.nanargmax(speed / self.vthr))
            text += (f", still moving at {speed[k]:.4g} rad/s ({self.names[k]}; settle.velocity_threshold "
                     f"{self.vthr[k]:g}) over the hold window")
        return text + self._scaling_note()

    def _scaling_note(self) -> str:
        """The speed slider, when it was below full during the move (the timeout stretched by it)."""
        if self._scaling_min >= 0.999:
            return ""
        wall = (self.now_ns - self._command_arrival) * 1e-9
        return (f"; the speed scaling was down to {100 * self._scaling_min:.0f} % (now {100 * self.scaling:.0f} %): "
                f"{wall:.1f} s of wall time were {self._scaled_ns * 1e-9:.1f} s of the controller's")

    def waiting_for(self) -> str:
        """The stream the waiting sample still needs."""
        return "sensation" if self._sample.sensation is None else "ground_truth"

    def _fail_waiting(self, verdict: Optional[tuple[str, str]] = None) -> None:
        """The waiting sample timed out: why (``verdict``: the skew verdict when it is known already)."""
        stream = self.waiting_for()
        reason, detail = verdict if verdict is not None else self._skewed(stream)
        if reason:
            self._fail(reason, detail)
        elif self._wait_issue:
            self._fail(self._wait_issue, f"the {stream} has zero header stamps")
        else:
            self._fail("sensation_missing" if stream == "sensation" else "ground_truth_missing",
                       f"none stamped after settling arrived within settle.sensation_timeout="
                       f"{self.cfg.sensation_timeout:g} s")

    def end(self) -> None:
        """End of input (shutdown, end of a bag): a sample still in progress fails as a timeout."""
        self.rejected["joint_missing"] += self._joints.end()
        if self._phase == "moving":
            self._fail(self._last_issue or "timeout", self._moving_detail())
        elif self._phase == "waiting":
            self._fail_waiting()

    # ------------------------------------------------------------------ completion
    def _try_complete(self) -> None:
        if self._phase != "waiting":
            return
        s = self._sample
        if s.sensation is None:
            hit = self._take(self._sens, "sensation", "sensation")
            if hit is None:
                return
            values = self._decoded(hit.values)
            if values is None:
                return
            s.sensation, s.sensation_stamp_ns = values, hit.stamp_ns
        if self.gt_dims and s.ground_truth is None:
            hit = self._take(self._gt, "ground_truth", "ground truth")
            if hit is None:
                return
            if hit.values is None:
                self._fail("ground_truth_missing", "the first position after settling was invalid")
                return
            s.ground_truth = hit.values
        self._complete()

    def _complete(self) -> None:
        """The sample has its readings: a good one."""
        self.samples_ok += 1
        self.consecutive_failures = 0
        self.recent_failures.clear()
        self._finish()

    def _take(self, buf: ReadingBuffer, stream: str, what: str) -> Optional[Stamped]:
        """The waiting sample's reading from one stream: the first stamped at or after settling, or
        None while there is none yet, or when the stream's clock disagrees (the sample then fails)."""
        if not buf:
            return None
        reason, detail = self._skewed(stream)
        if reason:
            self._fail(reason, detail)
            return None
        if not self.segmentation.reading_ok(buf, self._sample.settled_stamp_ns, what):
            return None
        return buf.take(self._sample.settled_stamp_ns)

    def _decoded(self, values: SensationValue) -> Optional[np.ndarray]:
        """A taken sensation's values (an image decoded now), or None when it is unusable: the
        sample fails, naming why."""
        if isinstance(values, RawImage):
            try:
                values = values.decode()
            except ValueError as exc:
                self.rejected["invalid_reading"] += 1
                self._fail("invalid_reading", str(exc))
                return None
            if values.size != self.cfg.sensation_size or not np.all(np.isfinite(values)):
                self.rejected["invalid_reading"] += 1
                self._fail("invalid_reading", f"image of {values.size} values: sensation.size="
                                              f"{self.cfg.sensation_size}")
                return None
        if values is None:
            self._fail("invalid_reading", "the first reading after settling was invalid")
        return values

    def _fail(self, reason: str, detail: str = "") -> None:
        self._sample.failure = reason
        self._sample.detail = detail
        self.failures[reason] += 1
        self.consecutive_failures += 1
        self.recent_failures[reason] += 1
        self.last_failure = self._sample
        self._finish()

    def _finish(self) -> None:
        s, self._sample = self._sample, None
        self._phase = "idle"
        self.segmentation.finished()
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


def skew_verdict(p: Pairer, stream: str, latency_ns: Optional[int], floor_ns: Optional[int]) -> tuple[str, str]:
    """('', '') when a stream whose latency (arrival - stamp) is ``latency_ns`` can be trusted against
    joint states whose least latency is ``floor_ns``, else (the failure, why). Only a stream stamped
    *ahead* of the joint states by more than clock.max_skew mis-pairs (a reading taken before
    settling looks as if taken after): that is ``clock_skew``. One that arrives late (transport, a
    loaded driver, or a clock behind) pairs correctly, only later, until sensation.max_latency:
    beyond it the sample fails as ``latency``. A function of the two values, so the batched pairing
    (:mod:`.batch`) asks it with the values at any message."""
    if latency_ns is None or floor_ns is None:
        return "", ""
    skew = latency_ns - floor_ns
    lat = (f"latency arrival - stamp: {stream} {latency_ns * 1e-9:.3f} s, joint "
           f"states {floor_ns * 1e-9:.3f} s, the least seen")
    if skew < -p.max_skew_ns:
        return "clock_skew", (f"the {stream} stamps are {-skew * 1e-9:.3f} s ahead of the joint states' ({lat}; "
                              f"clock.max_skew={p.cfg.max_skew:g} s)")
    if skew > p.max_latency_ns:
        return "latency", (f"the {stream} arrives {skew * 1e-9:.3f} s later than the joint states after its stamp "
                           f"({lat}; sensation.max_latency={p.cfg.max_latency:g} s)")
    return "", ""
