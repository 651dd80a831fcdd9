"""The readings (sensations, ground-truth positions) a sample may still take, in stamp order:
bounded in count and, for sensations, in bytes (an image stays raw until paired)."""
from __future__ import annotations

import collections
from typing import Optional

from .readings import Stamped


class ReadingBuffer:
    def __init__(self, max_items: int, max_bytes: Optional[int] = None) -> None:
        self.max_items, self.max_bytes = int(max_items), max_bytes
        self._q: collections.deque[Stamped] = collections.deque()
        self.bytes = 0

    def __len__(self) -> int:
        return len(self._q)

    def __bool__(self) -> bool:
        return bool(self._q)

    def append(self, item: Stamped) -> int:
        """Keep ``item``; returns how many of the oldest were dropped for the bounds."""
        self._q.append(item)
        self.bytes += item.nbytes
        dropped = 0
        while len(self._q) > self.max_items or (
                self.max_bytes is not None and self.bytes > self.max_bytes and len(self._q) > 1):
            self._pop()
            dropped += 1
        return dropped

    def drop_before(self, stamp: int) -> None:
        """No sample can take a reading stamped before ``stamp``: drop them."""
        while self._q and self._q[0].stamp_ns < stamp:
            self._pop()

    def first_from(self, stamp: int) -> Optional[Stamped]:
        """The first reading stamped at or after ``stamp`` (the earlier ones dropped), kept."""
        self.drop_before(stamp)
        return self._q[0] if self._q else None

    def take(self, stamp: int) -> Optional[Stamped]:
        """The first reading stamped at or after ``stamp``, taken out with everything before it
        (a reading is used at most once)."""
        return self._pop() if self.first_from(stamp) is not None else None

    def clear(self) -> None:
        self._q.clear()
        self.bytes = 0

    def _pop(self) -> Stamped:
        item = self._q.popleft()
        self.bytes -= item.nbytes
        return item
