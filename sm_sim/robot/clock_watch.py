"""Each stream's latency (arrival minus stamp), watched: a clock offset persists, a backlog (a
starved process reading a reliable stream late) passes, so the minimum over a 10 s window sees
through a backlog of a few seconds; its drift from the first such minimum means a stepping clock."""
from __future__ import annotations

import collections
from typing import Optional

import numpy as np

LATENCY_WINDOW_NS = 10_000_000_000


class LatencyWatch:
    """One stream's latency (arrival minus stamp): the minimum over the last 10 s of arrivals
    (transport jitter and backlogs only add), and its drift from the first such minimum."""

    def __init__(self, window_ns: int = LATENCY_WINDOW_NS) -> None:
        self.window = int(window_ns)
        self._q: collections.deque = collections.deque()   # (arrival, latency), latencies increasing
        self._first: Optional[int] = None
        self.baseline: Optional[int] = None
        self.last: Optional[int] = None       # the latest arrival's latency
        self.floor: Optional[int] = None      # the least latency ever seen (a backlog never lowers it)

    def add(self, arrival_ns: int, stamp_ns: int) -> None:
        lat = self.last = arrival_ns - stamp_ns
        self.floor = lat if self.floor is None else min(self.floor, lat)
        q = self._q
        while q and q[-1][1] >= lat:
            q.pop()
        q.append((arrival_ns, lat))
        while q[0][0] < arrival_ns - self.window:
            q.popleft()
        if self._first is None:
            self._first = arrival_ns
        elif self.baseline is None and arrival_ns - self._first >= self.window:
            self.baseline = q[0][1]

    def add_many(self, arrivals: np.ndarray, stamps: np.ndarray, drift_ns: int) -> tuple[np.ndarray, np.ndarray, list]:
        """:meth:`add` of each (arrival, stamp) in turn, with the pairer's drift check after each
        (a drift beyond ``drift_ns`` from the baseline resets it), at once: (the latency_ns after
        each add, the floor after each, [(add index, drift)]). The watch ends as the adds leave it."""
        arrivals = np.asarray(arrivals, np.int64)
        n = arrivals.size
        if not n:
            return np.zeros(0, np.int64), np.zeros(0, np.int64), []
        lat = arrivals - np.asarray(stamps, np.int64)
        held = len(self._q)
        times = np.concatenate([np.fromiter((a for a, _ in self._q), np.int64, held), arrivals])
        lats = np.concatenate([np.fromiter((v for _, v in self._q), np.int64, held), lat])
        lo = np.searchsorted(times, arrivals - self.window, side="left")   # the window: arrivals >= a - window
        window_min = range_min(lats, lo, np.arange(held, held + n))
        floor = np.minimum.accumulate(lat if self.floor is None else np.minimum(lat, self.floor))
        first = self._first if self._first is not None else int(arrivals[0])
        base, k, drifts = self.baseline, 0, []
        if base is None:             # the first add after a window's time from the first sets the baseline
            start = 0 if self._first is not None else 1
            later = np.flatnonzero(arrivals[start:] - first >= self.window)
            k = start + int(later[0]) if later.size else n
            base = int(window_min[k]) if k < n else None
        while k < n:
            beyond = np.flatnonzero(np.abs(window_min[k:] - base) > drift_ns)
            if not beyond.size:
                break
            k += int(beyond[0])
            drifts.append((k, int(window_min[k]) - base))
            base = int(window_min[k])
            k += 1
        self._first, self.baseline, self.last, self.floor = first, base, int(lat[-1]), int(floor[-1])
        tail_t, tail_l = times[lo[-1]:], lats[lo[-1]:]
        later_min = np.append(np.minimum.accumulate(tail_l[::-1])[::-1][1:], np.iinfo(np.int64).max)
        keep = tail_l < later_min    # what the deque keeps: each entry below every later one
        self._q = collections.deque(zip(tail_t[keep].tolist(), tail_l[keep].tolist()))
        return window_min, floor, drifts

    @property
    def latency_ns(self) -> Optional[int]:
        return self._q[0][1] if self._q else None

    @property
    def lag_ns(self) -> Optional[int]:
        """How far behind the stream's latest reading arrived, beyond the least latency ever seen
        (a backlog: a starved reader takes a reliable stream late; the clock offset cancels). The
        floor, not the window's minimum: a starved bridge's backlog grew from 1.3 to 2.4 s over
        more than the 10 s window, the window's minimum rose with it and the lag read ~0."""
        return None if self.last is None or self.floor is None else max(0, self.last - self.floor)

    def drift_ns(self) -> Optional[int]:
        if self.baseline is None or not self._q:
            return None
        return self._q[0][1] - self.baseline


def range_min(values: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """``min(values[lo[i]:hi[i] + 1])`` for every i, from a sparse table (log2 n levels of minima)."""
    lo, hi = np.asarray(lo, np.intp), np.asarray(hi, np.intp)
    level = np.frexp((hi - lo + 1).astype(np.float64))[1] - 1      # floor(log2(length)), exactly
    out = np.empty(lo.size, values.dtype)
    table, span = values, 1
    for j in range(int(level.max()) + 1 if lo.size else 0):
        sel = np.flatnonzero(level == j)
        if sel.size:
            out[sel] = np.minimum(table[lo[sel]], table[hi[sel] - span + 1])
        table = np.minimum(table[:-span], table[span:])
        span *= 2
    return out
