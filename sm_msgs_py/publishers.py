"""Publishers that account what they write: :class:`CountingPublisher` counts it, so a run can
compare it with what arrived; :class:`HeldPublisher` never overwrites a latest value some reader
has not acknowledged yet (a link outage then delays values instead of losing them)."""
from __future__ import annotations

import threading
from collections import deque
from typing import Any, Callable

from rclpy.duration import Duration
from rclpy.publisher import Publisher


class CountingPublisher(Publisher):
    """A publisher that counts what it published, so a run can compare it with what arrived."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.published = 0

    def publish(self, msg: Any) -> None:
        super().publish(msg)
        self.published += 1


class HeldPublisher(CountingPublisher):
    """A latest-value writer (reliable, depth 1) that never overwrites a value some matched reader
    has not acknowledged yet: the new value waits here, in order, and goes out once every reader
    has the previous one (:meth:`flush`, from the node's timer).

    Why: with depth 1 a reader cut off by a link outage (still matched, not acknowledging) lost
    every value published meanwhile; the bag of a two-host run then lacked points of the learning
    curve. Depth 1 stays on the wire, so a late joiner still gets the latest value written, at
    once, and alone. Local readers acknowledge within a few milliseconds, so nothing waits in
    normal running. At most ``HOLD_LIMIT`` values wait; beyond that the oldest waiting value is
    superseded and counted (``superseded.<topic>``); ``held.<topic>`` is what waits now."""

    HOLD_LIMIT = 256

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.held: deque = deque()
        self.superseded = 0
        self._hold_lock = threading.Lock()
        self.on_hold: Callable[[], None] | None = None  # the node starts its flush timer

    def publish(self, msg: Any) -> None:
        with self._hold_lock:
            self.held.append(msg)
            if len(self.held) > self.HOLD_LIMIT:
                self.held.popleft()
                self.superseded += 1
            waiting = self._flush_locked()
        if waiting and self.on_hold is not None:
            self.on_hold()

    def flush(self) -> int:
        """Write what waits, one value per acknowledgement; returns how many still wait."""
        with self._hold_lock:
            return self._flush_locked()

    def _flush_locked(self) -> int:
        while self.held and self.wait_for_all_acked(Duration(seconds=0)):
            super().publish(self.held.popleft())
        return len(self.held)
