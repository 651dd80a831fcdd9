"""The batched pairing's stream pass: over a run of messages, which ones each stream accepts, its
latency watch after each, the counters, and the stream state the Pairer is left in, with arrays.

Why its own pass: none of it depends on the samples (a message is accepted or rejected, and its
latency watched, whatever phase the pairer is in), so it runs once over many commands, and the
sample pass (:mod:`.batch_samples`) asks it for the values at any message."""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Optional

import numpy as np

from .events import COMMAND, FOREIGN, GROUND_TRUTH, JOINTS, SENSATION, Events
from .pairing import skew_verdict

if TYPE_CHECKING:
    from .pairing import Pairer

_LOWEST = np.iinfo(np.int64).min


def _accepted(stamps: np.ndarray, newest: Optional[int]) -> np.ndarray:
    """Which stamps a stream takes: those not before any earlier one (a rejected stamp is below the
    newest taken, so the newest taken is the running maximum of all before)."""
    if not stamps.size:
        return np.zeros(0, bool)
    before = np.maximum.accumulate(np.concatenate(([_LOWEST if newest is None else newest], stamps)))[:-1]
    return stamps >= before


@dataclass
class Stream:
    """One stream's accepted messages in a run, and its latency watch after each of them."""
    events: np.ndarray           # their places in the run
    stamps: np.ndarray           # their stamps as the pairer counts them
    rows: np.ndarray             # their rows in the stream's columns (Events)
    latency: np.ndarray          # the watch's latency_ns after each
    floor: np.ndarray            # the least latency seen, after each
    latency0: Optional[int]      # both before the run
    floor0: Optional[int]

    def between(self, start: int, end: int) -> tuple[int, int]:
        """The accepted messages at run places start <= e < end, as a slice (lo, hi)."""
        lo, hi = np.searchsorted(self.events, (start, end))
        return int(lo), int(hi)

    def latency_at(self, e: int) -> Optional[int]:
        k = int(np.searchsorted(self.events, e, side="right")) - 1
        return self.latency0 if k < 0 else int(self.latency[k])

    def floor_at(self, e: int) -> Optional[int]:
        k = int(np.searchsorted(self.events, e, side="right")) - 1
        return self.floor0 if k < 0 else int(self.floor[k])


class StreamPass:
    """Run ``[a, b)`` of ``ev``: computed, and the Pairer's stream state set to what feeding the run
    message by message leaves (the clock excepted: the sample pass moves it, :meth:`finish` ends it)."""

    def __init__(self, p: "Pairer", ev: Events, a: int, b: int) -> None:
        self.p, self.offset = p, a
        kind, rows = ev.kind[a:b], ev.row[a:b]
        self.now0 = p.now_ns
        self.now = np.maximum.accumulate(np.maximum(ev.arrival[a:b], p.now_ns))
        now = self.now
        at = {k: np.flatnonzero(kind == k) for k in (JOINTS, FOREIGN, SENSATION, GROUND_TRUTH)}
        j, s, g = at[JOINTS], at[SENSATION], at[GROUND_TRUTH]
        js = ev.js_stamp[rows[j]] if p.cfg.joint_stamp_source == "header" else now[j]
        ss = ev.sens_stamp[rows[s]] - p.latency_ns if p.cfg.sensation_stamp_source != "arrival" else now[s]
        gs = ev.gt_stamp[rows[g]] if not p.gt_arrival else now[g]
        ja, sa, ga = _accepted(js, p._joints._newest), _accepted(ss, p._sens_stamp), _accepted(gs, p._gt_stamp)
        warnings: list = []
        self.js = self._watch("joint_states", j[ja], js[ja], rows[j][ja], warnings)
        self.sens = self._watch("sensation", s[sa], ss[sa], rows[s][sa], warnings)
        self.gt = self._watch("ground_truth", g[ga], gs[ga], rows[g][ga], warnings)
        checked = kind != COMMAND           # a rejected ground truth returns before the timeouts
        checked[g[~ga]] = False
        self.checks = np.flatnonzero(checked)
        self._checks_now = now[self.checks]
        for _, stream, drift, latency in sorted(warnings, key=lambda w: w[0]):
            p.warnings.append(p.drift_text(stream, drift, latency))
        rejected = {"stamp_backwards": int((~ja).sum() + (~sa).sum() + (~ga).sum()),
                    "invalid_reading": int((~ev.sens_valid[self.sens.rows]).sum()),
                    "invalid_ground_truth": int((~ev.gt_valid[self.gt.rows]).sum())}
        for reason, count in rejected.items():
            if count:
                p.rejected[reason] += count
        p.joint_states += j.size + at[FOREIGN].size
        p.foreign_joint_states += at[FOREIGN].size
        p.sensations += s.size
        if j.size or at[FOREIGN].size:
            p._joints.expired = 0
        if s.size:
            p.last_sensation_arrival_ns = int(now[s[-1]])
        if self.sens.stamps.size:
            p._sens_stamp = int(self.sens.stamps[-1])
        if self.gt.stamps.size:
            p._gt_stamp = int(self.gt.stamps[-1])
        self._joint_state(ev)

    def _watch(self, stream: str, events: np.ndarray, stamps: np.ndarray, rows: np.ndarray, warnings: list) -> Stream:
        w = self.p.latency[stream]
        latency0, floor0 = w.latency_ns, w.floor
        latency, floor, drifts = w.add_many(self.now[events], stamps, self.p.drift_ns)
        warnings += [(int(events[k]), stream, d, int(latency[k])) for k, d in drifts]
        return Stream(events, stamps, rows, latency, floor, latency0, floor0)

    def _joint_state(self, ev: Events) -> None:
        """The merged joint state, the pose and the last two observations, as the last accepted left them."""
        p, js = self.p, self.js
        if not js.rows.size:
            return
        obs = [(int(st), ev.js_pos[r].copy(), ev.js_vel[r].copy()) for st, r in
               zip(js.stamps[-2:].tolist(), js.rows[-2:].tolist())]
        if len(obs) == 1:
            obs.insert(0, p._last_obs)
        p._prev_obs, p._last_obs = obs
        stamp, pos, vel = p._last_obs
        p.pose = pos
        m = p._joints
        m._stamp.fill(stamp)
        m._pos[:] = pos
        m._vel[:] = vel
        m._newest = stamp

    def now_before(self, e: int) -> int:
        """The clock before run place ``e``."""
        return int(self.now[e - 1]) if e > 0 else self.now0

    def first_check(self, after: int, end: int, limit: int) -> Optional[int]:
        """The first run place e with after < e < end where the pairer checks its timeouts with the
        clock beyond ``limit``, or None."""
        k = max(int(np.searchsorted(self.checks, after, side="right")),
                int(np.searchsorted(self._checks_now, limit, side="right")))
        return int(self.checks[k]) if k < self.checks.size and self.checks[k] < end else None

    def verdict(self, stream: str, e: int) -> tuple[str, str]:
        """The skew verdict on ``stream`` at run place ``e`` (after that message's own latency)."""
        watch = self.sens if stream == "sensation" else self.gt
        return skew_verdict(self.p, stream, watch.latency_at(e), self.js.floor_at(e))

    def finish(self) -> None:
        self.p.now_ns = int(self.now[-1])
