"""The batched pairing's sample pass: one command's sample from a run's arrays.

What :class:`.segmentation.CommandSegmentation` and the Pairer's readings do message by message,
here over the command's interval (the command and what follows until the next): the error ratio
of every joint state at once, the hold test (the Pairer's own :class:`HoldWindow`, fed only the
joint states within tolerance) up to the settle timeout, then the first reading of each stream
stamped at or after settling, checked against its clock (:meth:`StreamPass.verdict`) where the
Pairer would check it. The outcome goes through the Pairer's own methods (``command``, ``_fail``,
``_complete``); a sample still open at the interval's end is left in the Pairer as it would be."""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .readings import Stamped
from .segmentation import hold_speed, wrap

if TYPE_CHECKING:
    from .batch_streams import StreamPass
    from .events import Events
    from .pairing import Pairer


def command_interval(p: "Pairer", sp: "StreamPass", ev: "Events", c: int, d: int) -> None:
    """Run places [c, d): the command at c, then its sample."""
    a = sp.offset
    p.now_ns = sp.now_before(c)
    p.command(ev.targets[int(ev.row[a + c])], int(ev.arrival[a + c]))
    cmd_arrival = p.now_ns
    lo, hi = sp.js.between(c + 1, d)
    events, rows = sp.js.events[lo:hi], sp.js.rows[lo:hi]
    stamps = sp.js.stamps[lo:hi].tolist()
    err = ev.js_pos[rows] - p._sample.target
    if p._any_continuous:
        err = np.where(p.continuous, wrap(err), err)
    vel = ev.js_vel[rows]
    ratio = (np.abs(err) / p.tol).max(axis=1) if rows.size else np.zeros(0)
    out = ratio > 1.0
    timeout = sp.first_check(c, d, cmd_arrival + p.settle_timeout_ns)
    seen = len(stamps) if timeout is None else int(np.searchsorted(events, timeout, side="right"))
    settled, last = _hold(p, stamps, err, vel, ratio, out, seen)
    observed = settled + 1 if settled is not None else seen
    outside = np.flatnonzero(out[:observed])
    if outside.size:              # the pairer's notes of states outside the tolerance: the closest,
        p._not_before = stamps[int(outside[-1])]      # unless one within it was noted (always closer)
        if p._closest is None:
            j = int(outside[np.argmin(ratio[outside])])
            p._closest = ((float(ratio[j]), math.inf), err[j], None)
    if settled is not None:
        e = int(events[settled])
        p.now_ns = int(sp.now[e])
        p._scaled_ns = float(p.now_ns - cmd_arrival)
        p.segmentation.settle(stamps[settled])
        _waiting(p, sp, ev, c, d, e)
    elif timeout is not None:
        p.now_ns = int(sp.now[timeout])
        p._scaled_ns = float(p.now_ns - cmd_arrival)
        p._fail(p._last_issue or "timeout", p._moving_detail())
    else:                         # still moving at the next command: left as the pairer would be
        if last != len(stamps) - 1:
            p._win.clear()
        _buffer(p, sp, ev, c, d, p._not_before, 0, 0)


def _hold(p: "Pairer", stamps: list, err: np.ndarray, vel: np.ndarray, ratio: np.ndarray, out: np.ndarray,
          seen: int) -> tuple:
    """The hold test over the first ``seen`` joint states: (the settling one or None, the last one fed)."""
    win, prev = p._win, -2
    ratios = ratio.tolist()
    for j in np.flatnonzero(~out[:seen]).tolist():
        if j != prev + 1:
            win.clear()           # a state outside the tolerance came between
        prev = j
        if not win.add(stamps[j], err[j], vel[j]):
            continue
        lo = j + 1 - len(win)     # the window: the last states of this run, rows of the arrays
        speed = hold_speed(stamps[lo:j + 1], err[lo:j + 1], vel[lo:j + 1])
        if speed is not None and bool((speed <= p.vthr).all()):
            return j, j
        p._note(ratios[j], err[j], speed)
    return None, prev


def _candidates(stream, c: int, d: int, settled: int) -> tuple[list, list, list]:
    """A stream's accepted readings in [c, d) stamped at or after settling: (places, stamps, rows)."""
    lo, hi = stream.between(c + 1, d)
    keep = stream.stamps[lo:hi] >= settled
    return (stream.events[lo:hi][keep].tolist(), stream.stamps[lo:hi][keep].tolist(),
            stream.rows[lo:hi][keep].tolist())


def _waiting(p: "Pairer", sp: "StreamPass", ev: "Events", c: int, d: int, e_settled: int) -> None:
    s = p._sample
    settled = s.settled_stamp_ns
    sens = _candidates(sp.sens, c, d, settled)
    gt = _candidates(sp.gt, c, d, settled) if p.gt_dims else ([], [], [])
    timeout = sp.first_check(e_settled, d, p._settled_arrival + p.sensation_timeout_ns)
    last = timeout if timeout is not None else d - 1
    # where the pairer tries to complete it: at settling, then as each candidate arrives
    points = sorted({e_settled, *(e for e in sens[0] + gt[0] if e_settled < e <= last)})
    taken = [0, 0]
    for e in points:
        p.now_ns = int(sp.now[e])
        if _try(p, sp, ev, e, sens, gt, taken):
            return
    if timeout is not None:
        p.now_ns = int(sp.now[timeout])
        p._fail_waiting(sp.verdict(p.waiting_for(), timeout))
        return
    _buffer(p, sp, ev, c, d, settled, *taken)


def _try(p: "Pairer", sp: "StreamPass", ev: "Events", e: int, sens: tuple, gt: tuple, taken: list) -> bool:
    """The Pairer's ``_try_complete`` at run place ``e``; True when the sample is done (either way)."""
    s = p._sample
    if s.sensation is None:
        got = _take(p, sp, e, "sensation", sens, taken, 0, ev.sens_valid, ev.sens_values,
                    ("invalid_reading", "the first reading after settling was invalid"))
        if got is None or got is False:
            return got is False
        s.sensation, s.sensation_stamp_ns = got
    if p.gt_dims and s.ground_truth is None:
        got = _take(p, sp, e, "ground_truth", gt, taken, 1, ev.gt_valid, ev.gt_values,
                    ("ground_truth_missing", "the first position after settling was invalid"))
        if got is None or got is False:
            return got is False
        s.ground_truth = got[0]
    p._complete()
    return True


def _take(p: "Pairer", sp: "StreamPass", e: int, stream: str, queue: tuple, taken: list, k: int,
          valid: np.ndarray, values: np.ndarray, invalid: tuple[str, str]):
    """The stream's next reading for the sample at run place ``e`` (``queue``: places, stamps, rows;
    ``taken[k]`` how many it has used): None while none has come, False when the sample failed on
    it (the stream's clock, or an invalid reading), else (value, stamp)."""
    i = taken[k]
    places, stamps, rows = queue
    if i >= len(places) or places[i] > e:
        return None
    reason, detail = sp.verdict(stream, e)
    if reason:
        p._fail(reason, detail)
        return False
    taken[k] += 1
    if not valid[rows[i]]:
        p._fail(*invalid)
        return False
    return values[rows[i]].copy(), stamps[i]


def _buffer(p: "Pairer", sp: "StreamPass", ev: "Events", c: int, d: int, since: int, skip_s: int, skip_g: int) -> None:
    """A sample still open at the interval's end: its buffers hold the accepted readings stamped at
    or after ``since`` that it has not taken (the first ``skip_*`` of them)."""
    for stream, buf, values, valid, skip in ((sp.sens, p._sens, ev.sens_values, ev.sens_valid, skip_s),
                                             (sp.gt, p._gt, ev.gt_values, ev.gt_valid, skip_g)):
        if stream is sp.gt and not p.gt_dims:
            continue
        _, stamps, rows = _candidates(stream, c, d, since)
        for st, r in zip(stamps[skip:], rows[skip:]):
            v = values[r].copy() if valid[r] else None
            nbytes = v.nbytes if v is not None and stream is sp.sens else 0
            buf.append(Stamped(st, v, nbytes))
