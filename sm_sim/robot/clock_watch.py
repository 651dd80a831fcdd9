"""Each stream's latency (arrival minus stamp), watched: a clock offset persists, a backlog (a
starved process reading a reliable stream late) passes, so the minimum over a 10 s window sees
through a backlog of a few seconds; its drift from the first such minimum means a stepping clock."""
from __future__ import annotations

import collections
from typing import Optional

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
