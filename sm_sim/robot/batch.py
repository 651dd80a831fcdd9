"""The Pairer fed a run of messages at once: how the offline pairing (``sm-replay --robot``) reads a bag.

Why: the Pairer spends 10-20 us of Python on each joint state, and a recorded session has hundreds
of thousands. Here the work is cut at the commands (a command and the messages until the next:
its *interval*; the pairer resets its sample at every command): the streams' work over many
intervals at once (:mod:`.batch_streams`), then each command's sample from those arrays
(:mod:`.batch_samples`). The Pairer stays the one state, so both paths give the same transitions
and counters: an interval the arrays cannot take (a message marked unusual, more readings than
the buffer holds, split joint states still pending, ``segmentation: stillness``, a speed slider)
goes to the Pairer message by message, and after a batched run the Pairer is as those messages
one by one would have left it."""
from __future__ import annotations

from typing import Callable

import numpy as np

from .batch_samples import command_interval
from .batch_streams import StreamPass
from .events import COMMAND, FOREIGN, GROUND_TRUTH, JOINTS, SENSATION, Events
from .pairing import SENSATION_BUFFER, Pairer


def intervals(ev: Events) -> list[tuple[int, int]]:
    """[start, end) of each interval: what comes before the first command, then each command on."""
    starts = np.flatnonzero(ev.kind == COMMAND).tolist()
    if not starts or starts[0] != 0:
        starts.insert(0, 0)
    return list(zip(starts, starts[1:] + [len(ev)]))


def batchable(p: Pairer, ev: Events, spans: list[tuple[int, int]]) -> np.ndarray:
    """Which intervals the arrays take exactly: every message usual, and no more readings than the
    buffers hold (so none is dropped for the bounds)."""
    if not spans:
        return np.zeros(0, bool)
    starts = np.array([s for s, _ in spans])
    per = lambda mask: np.add.reduceat(mask.astype(np.int64), starts)  # noqa: E731 - per interval
    sens = ev.kind == SENSATION
    nbytes = np.zeros(len(ev), np.int64)
    usual = sens & ev.usual                 # (an unusual one has no row: its interval is not batched anyway)
    nbytes[usual] = np.where(ev.sens_valid[ev.row[usual]], ev.sens_values.shape[1] * 4, 0)
    return ((per(~ev.usual) == 0) & (per(sens) < SENSATION_BUFFER)
            & (per(ev.kind == GROUND_TRUTH) < SENSATION_BUFFER) & (per(nbytes) <= p.buffer_bytes))


def _mark_unusual(p: Pairer, ev: Events) -> None:
    """The Pairer's own rules on what the arrays do not follow: a zero header stamp where the stamp
    counts, a joint position that is not finite (rejections that name a timeout's reason)."""
    bad = np.zeros(len(ev), bool)
    for kinds, stamps, header in (((JOINTS, FOREIGN), ev.js_stamp, p.cfg.joint_stamp_source == "header"),
                                  ((SENSATION,), ev.sens_stamp, p.cfg.sensation_stamp_source != "arrival"),
                                  ((GROUND_TRUTH,), ev.gt_stamp, not p.gt_arrival)):
        if header:
            at = np.flatnonzero(np.isin(ev.kind, kinds) & ev.usual)      # (an unusual message has no row)
            bad[at] |= stamps[ev.row[at]] == 0
    at = np.flatnonzero((ev.kind == JOINTS) & ev.usual)
    bad[at] |= ~np.isfinite(ev.js_pos[ev.row[at]]).all(axis=1)
    ev.usual &= ~bad


def feed(p: Pairer, ev: Events, one: Callable[[int], None]) -> int:
    """Feed ``ev`` to ``p`` in order: batched where it can be, else ``one(i)`` feeds message i to
    the Pairer itself. Returns how many messages went in batches."""
    if not len(ev):
        return 0
    if p.stillness or p.scaling != 1.0:
        for i in range(len(ev)):
            one(i)
        return 0
    _mark_unusual(p, ev)
    spans = intervals(ev)
    ok = batchable(p, ev, spans)
    done = i = 0
    while i < len(spans):
        start, end = spans[i]
        if ok[i] and (ev.kind[start] == COMMAND or p._phase == "idle") and not p._joints._pending:
            j = i + 1
            while j < len(spans) and ok[j]:
                j += 1
            _run(p, ev, spans[i:j])
            done += spans[j - 1][1] - start
            i = j
            continue
        for k in range(start, end):
            one(k)
        i += 1
    return done


def _run(p: Pairer, ev: Events, spans: list[tuple[int, int]]) -> None:
    """Consecutive batchable intervals: the streams over all of them, then each command's sample."""
    a, b = spans[0][0], spans[-1][1]
    sp = StreamPass(p, ev, a, b)
    for start, end in spans:
        if ev.kind[start] == COMMAND:
            command_interval(p, sp, ev, start - a, end - a)
    sp.finish()
    if p._phase == "moving":
        p._scaled_ns = float(p.now_ns - p._command_arrival)
