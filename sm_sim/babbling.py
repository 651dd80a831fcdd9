"""Motor babbling, the explorer's core (pure; no ROS): uniform draws over the motor space a world
description gives, and flow control of the command messages in flight, from the simulator's (or
robot bridge's) processed counters."""
from __future__ import annotations

from typing import Any

import numpy as np

COUNTERS = ("messages", "commands", "attempted", "valid")


class FlowControl:
    """Commands in flight, from the simulator's processed counters (pure; no ROS).

    The simulator's counters are totals since *its* start; here they are totals of this run:
    when they go back (a restarted simulator) the last values are added to a base, and
    whatever was in flight is taken as gone. When nothing is acknowledged for ``ack_timeout``
    seconds while messages are in flight, those are presumed lost and the window opens again;
    a later acknowledgement that shows they were only late moves the estimate back.
    """

    def __init__(self, window: int, ack_timeout: float = 5.0) -> None:
        self.window = max(1, int(window))
        self.ack_timeout = float(ack_timeout)
        self.sent_messages = 0
        self.sent_commands = 0
        self.sim = dict.fromkeys(COUNTERS, 0)    # latest report of the current simulator
        self.base = dict.fromkeys(COUNTERS, 0)   # totals of the simulators before it
        self.lost_messages = 0                   # presumed lost (lost commands: lost_commands)
        self.lost_commands = 0
        self.restarts = 0
        self.seen = False
        self._last_ack = None  # (messages acknowledged, time)
        self._commands_per_message: list[int] = []

    def total(self, key: str) -> int:
        return self.base[key] + self.sim[key]

    @property
    def acknowledged(self) -> int:
        return self.total("messages") + self.lost_messages

    @property
    def in_flight(self) -> int:
        return max(0, self.sent_messages - self.acknowledged)

    @property
    def commands_in_flight(self) -> int:
        return max(0, self.sent_commands - self.total("commands") - self.lost_commands)

    def report(self, values: dict[str, int], now: float) -> str:
        """Take one simulator status; returns a warning to log ('' when all is well)."""
        warning = ""
        if self.seen and values["messages"] < self.sim["messages"]:
            self.restarts += 1
            gone = self.in_flight
            self.lost_messages += gone
            self.lost_commands += self.commands_in_flight
            for k in COUNTERS:
                self.base[k] += self.sim[k]
            self.sim = dict.fromkeys(COUNTERS, 0)
            warning = (f"the simulator restarted (its counters went back to {values['messages']} messages); "
                       f"{gone} message(s) in flight taken as lost, flow control rebased")
        self.sim = {k: int(values[k]) for k in COUNTERS}
        self.seen = True
        # late acknowledgements of messages presumed lost: give the estimate back
        over = self.total("messages") + self.lost_messages - self.sent_messages
        if over > 0 and self.lost_messages:
            back = min(over, self.lost_messages)
            self.lost_messages -= back
        over_c = self.total("commands") + self.lost_commands - self.sent_commands
        if over_c > 0 and self.lost_commands:
            self.lost_commands -= min(over_c, self.lost_commands)
        if self._last_ack is None or self.acknowledged != self._last_ack[0]:
            self._last_ack = (self.acknowledged, now)
        return warning

    def sent(self, commands: int, now: float) -> None:
        if self.in_flight == 0:
            self._last_ack = (self.acknowledged, now)  # the acknowledgement clock starts with the first in flight
        self.sent_messages += 1
        self.sent_commands += commands

    def check_timeout(self, now: float) -> str:
        """Presume the messages in flight lost when none was acknowledged for ``ack_timeout`` s."""
        if not self.in_flight or self._last_ack is None or now - self._last_ack[1] < self.ack_timeout:
            return ""
        gone, gone_c = self.in_flight, self.commands_in_flight
        self.lost_messages += gone
        self.lost_commands += gone_c
        self._last_ack = (self.acknowledged, now)
        return (f"no acknowledgement from the simulator for {self.ack_timeout:.1f} s: {gone} command message(s) "
                f"presumed lost, window reopened")

    def can_send(self) -> bool:
        return self.in_flight < self.window

    def needed(self, target: int) -> int:
        """Commands still needed for ``target`` valid transitions if every pair in flight is valid."""
        half_pair = self.sim["commands"] - 2 * self.sim["attempted"]  # a first half awaiting its second
        return 2 * (target - self.total("valid")) - self.commands_in_flight - half_pair



class MotorSampler:
    """Uniform draws over a world description's motor space (box or lattice)."""

    def __init__(self, desc: Any, rng: np.random.Generator) -> None:
        """``desc``: a world description (``motor_low``, ``motor_high``, ``parameters['motor_values']``
        for a lattice), as the wire's WorldDescription carries it."""
        self.low = np.asarray(desc.motor_low)
        self.high = np.asarray(desc.motor_high)
        values = desc.parameters.get("motor_values")
        self.values = [np.asarray(v, dtype=np.float64) for v in values] if values else None
        self.rng = rng

    def sample(self, n: int) -> np.ndarray:
        if self.values is None:
            return self.rng.uniform(self.low, self.high, size=(n, self.low.size))
        return np.stack([v[self.rng.integers(0, v.size, size=n)] for v in self.values], axis=1)

    def sample_float32(self, n: int) -> np.ndarray:
        """Draws as float32 (the batch topic's type), kept inside the range after rounding."""
        m = self.sample(n).astype(np.float32)
        lo, hi = self.low.astype(np.float32), self.high.astype(np.float32)
        lo = np.where(lo < self.low, np.nextafter(lo, np.float32(np.inf)), lo)
        hi = np.where(hi > self.high, np.nextafter(hi, np.float32(-np.inf)), hi)
        return np.clip(m, lo, hi)
