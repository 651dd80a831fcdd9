"""The configured joints out of a driver's JointState messages: any order, extra joints ignored,
one set of joints split over several messages merged when their stamps lie within the bound.

Why its own part: a real driver publishes the arm's joints in its own order, a gripper's joints
beside them or on their own, and sometimes one message per joint group; only a complete set of
our joints, stamped within ``joint_states.stamp_bound``, is a joint state of the arm."""
from __future__ import annotations

import collections
import math
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np


@dataclass
class Merged:
    """What one message did: a rejection (``reason``), or accepted (ours), and when it completed a
    set of our joints, their positions and velocities (NaN where a joint reports none)."""
    reason: Optional[str] = None
    accepted: bool = False
    positions: Optional[np.ndarray] = None
    velocities: Optional[np.ndarray] = None
    foreign: bool = False            # it names none of our joints (a gripper's): not ours, not a fault


class JointMerger:
    def __init__(self, names: Sequence[str], bound_ns: int, header_stamps: bool) -> None:
        self.names = tuple(names)
        self.bound_ns = int(bound_ns)
        self.header_stamps = bool(header_stamps)
        n = len(self.names)
        self._stamp = np.full(n, -1, dtype=np.int64)     # per joint: stamp, position, velocity
        self._pos = np.zeros(n)
        self._vel = np.full(n, np.nan)
        self._pending: collections.deque = collections.deque()   # incomplete split messages: [stamp, missing]
        self._maps: dict = {}               # joint names as a driver sends them -> where ours are
        self.expired = 0                    # pending messages the last one found hopeless
        self._newest = -1                   # the newest stamp any joint has

    def add(self, names: Sequence[str], positions, velocities, stamp: int, header_stamp: int) -> Merged:
        """One message; ``stamp`` is what its joints count as (its header, or its arrival)."""
        self.expired = 0
        pos_all = np.asarray(positions, dtype=np.float64).reshape(-1)
        present, src, present_names, n_names = self._map(names)
        if n_names != pos_all.size:
            return Merged("invalid_joint_state")
        if header_stamp == 0 and self.header_stamps:
            return Merged("zero_stamp")
        if not present.size:
            return Merged(foreign=True)
        pos = pos_all[src]
        if not math.isfinite(float(pos.sum())) and not np.isfinite(pos).all():   # the sum: a quick look first
            return Merged("invalid_joint_state")
        if stamp < self._newest and (self._stamp[present] > stamp).any():
            return Merged("stamp_backwards")
        vel_all = np.asarray(velocities, dtype=np.float64).reshape(-1)
        vel = vel_all[src] if vel_all.size == pos_all.size else np.full(present.size, np.nan)
        if self._pending:
            self._expire(stamp, present_names)
        self._newest = max(self._newest, stamp)
        if present.size == len(self.names):       # every joint in one message (the common case): complete
            self._stamp.fill(stamp)               # (present is then every joint, in order)
            self._pos[:] = pos
            self._vel[:] = vel                    # non-finite: no velocity for that joint
            return Merged(accepted=True, positions=pos, velocities=vel)
        self._stamp[present] = stamp
        self._pos[present] = pos
        self._vel[present] = vel
        if np.any(stamp - self._stamp > self.bound_ns):   # never seen (-1) or too old: not complete yet
            missing = {self.names[j] for j in np.flatnonzero(stamp - self._stamp > self.bound_ns)}
            self._pending.append([stamp, missing])
            return Merged(accepted=True)
        return Merged(accepted=True, positions=self._pos.copy(), velocities=self._vel.copy())

    def end(self) -> int:
        """End of input: how many split messages were never completed (each a joint_missing)."""
        n = len(self._pending)
        self._pending.clear()
        return n

    def _expire(self, stamp: int, present: frozenset) -> None:
        """Complete the pending split messages this one fills in; count the hopeless."""
        keep = collections.deque()
        for item in self._pending:
            if stamp - item[0] > self.bound_ns:
                self.expired += 1
                continue
            item[1] -= present
            if item[1]:
                keep.append(item)
        self._pending = keep

    def _map(self, names: Sequence[str]) -> tuple:
        """(configured joints present, their places in the message, their names, the message's
        length): drivers send the same names every time, so the lookup is made once per list."""
        key = tuple(names)
        hit = self._maps.get(key)
        if hit is None:
            index = {nm: i for i, nm in enumerate(key)}
            present = np.array([j for j, nm in enumerate(self.names) if nm in index], dtype=np.intp)
            src = np.array([index[self.names[j]] for j in present], dtype=np.intp)
            hit = (present, src, frozenset(self.names[j] for j in present), len(key))
            if len(self._maps) < 64:      # a bounded cache: a driver that renames joints each time still works
                self._maps[key] = hit
        return hit
