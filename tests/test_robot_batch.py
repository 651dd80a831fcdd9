"""The batched pairing (sm_sim.robot.batch) against the Pairer fed message by message.

A session is simulated as plain values (commands, joint states, scans, tip positions) with what a
real arm's streams do: moves that outlast the next command or the settle timeout, stamps going
backwards, a sensor clock that steps ahead (clock_skew), falls far behind (latency) and drifts,
dropouts (sensation_missing, ground_truth_missing), invalid readings, a gripper's own joint states,
and now and then a split, zero-stamped or NaN joint state (the batch hands that command's interval
to the Pairer). The events are fed in chunks cut anywhere (mid-interval too); after every chunk the
whole Pairer state (counters, clocks, watches, merger, buffers, hold window, the open sample) must
equal the reference's, and so must every transition and every finished sample with its detail."""
from __future__ import annotations

import numpy as np
import pytest

from robot_cases import MS, config
from sm_sim.robot import Pairer, batch
from sm_sim.robot.events import COMMAND, FOREIGN, GROUND_TRUTH, JOINTS, SENSATION, Events

GT = {"topic": "/tip", "dims": 2, "held_out": 2}
VARIANTS = {
    "plain": dict(ground_truth=GT),
    "measured_continuous_velocities": dict(ground_truth=GT, motor_state="measured",
                                           joints={"continuous": ["j2"], "low": [-1.0, -4.0], "high": [1.0, 4.0],
                                                   "max_velocity": 100.0}),
    "arrival_stamps_latency": dict(ground_truth={**GT, "stamp_source": "arrival"},
                                   joint_states={"topic": "/joint_states", "stamp_source": "arrival"},
                                   sensation={"stamp_source": "arrival", "latency": 0.001}),
    "no_ground_truth": dict(clock={"max_skew": 0.1, "latency_drift": 0.05}),
}


def simulate(seed: int, commands: int = 100, velocities: bool = False):
    """[(kind, arrival, values...)] in the order the pairer gets them (arrivals now and then out of
    order). The commands' cases are shuffled: most plain, some preempted (the next command comes
    first), some timed out (a slow move), some with a dead sensor or tip stream; the sensor's clock
    runs 0.4 s ahead for two commands (its latency's window then fails samples as clock_skew)."""
    rng = np.random.default_rng(seed)
    cases = ["plain"] * (commands - 11) + ["preempted"] * 4 + ["slow"] * 3 + ["no_scan"] * 2 + ["no_tip"] * 2
    cases = [cases[i] for i in rng.permutation(commands)]
    out, t, pos, stall = [], 10 * MS, np.zeros(2), 0
    for k, case in enumerate(cases):
        target = rng.uniform(-0.9, 0.9, 2) if case != "slow" else np.where(pos > 0, -0.9, 0.9)   # slow: far
        gap = {"preempted": 30, "slow": 1400, "no_scan": 800, "no_tip": 800}.get(case, 250) * MS
        move = (1200 if case == "slow" else 40) * MS
        skew = 400 * MS if 10 <= k < 12 else 0
        start = pos.copy()
        out.append(("command", t, target))
        for u in range(2 * MS, gap, 2 * MS):
            a = min(1.0, u / move)
            pos = start + a ** 3 * (10 - 15 * a + 6 * a * a) * (target - start)
            q = pos + rng.normal(0, 2e-4, 2)
            rate = 30 * a * a * (1 - a) ** 2 * (target - start) / (move * 1e-9) if a < 1 else 0.0
            v = rate + rng.normal(0, 1e-3, 2) if velocities else np.full(2, np.nan)
            stamp, arr = t + u, t + u + int(rng.integers(200_000, 600_000))
            r = rng.random()
            if stall > 0 or r < 0.0008:       # j1 not reported for 10 ms: j2 waits for it, then is given up
                stall = stall - 1 if stall > 0 else 4
                out.append(("js", arr, ["j2", "gripper"], np.array([q[1], 0.0]), np.array([v[1], 0.0]), stamp))
            elif r < 0.0012:           # split, the second half late or lost
                out.append(("js", arr, ["j2", "gripper"], np.array([q[1], 0.0]), np.array([v[1], 0.0]), stamp))
                if rng.random() < 0.5:
                    out.append(("js", arr + 50_000, ["j1"], q[:1], v[:1], stamp + 50_000))
            elif r < 0.0017:
                out.append(("js", arr, ["gripper", "j1", "j2"], np.array([0.0, q[0], np.nan]), v, stamp))
            elif r < 0.002:
                out.append(("js", arr, ["j1", "j2"], q, v, 0))
            else:
                st = stamp - 7 * MS if rng.random() < 0.01 else stamp
                out.append(("js", arr, ["gripper", "j2", "j1"], np.array([0.0, q[1], q[0]]), np.array([0.0, v[1], v[0]]), st))
            if rng.random() < 0.02:
                out.append(("js", arr + 1000, ["gripper"], np.zeros(1), np.zeros(1), stamp))
            if u % (5 * MS) == 0:
                s_stamp = stamp - 2 * MS + skew - (9 * MS if rng.random() < 0.01 else 0)
                values = (1.0 + pos.sum() + np.arange(3)).astype(np.float32)
                if case != "no_scan" or u < 20 * MS:
                    out.append(("sens", arr + 300_000, None if rng.random() < 0.05 else values, s_stamp))
                if case != "no_tip" or u < 20 * MS:
                    point = np.array([pos[0], pos[1], 0.0]) if rng.random() > 0.02 else np.array([np.nan, 0, 0])
                    out.append(("gt", arr + 100_000, point, stamp - (9 * MS if rng.random() < 0.01 else 0)))
        t += gap
    out.sort(key=lambda m: m[1])
    for i in rng.choice(len(out), len(out) // 200, replace=False):     # a late message: arrives out of order
        m = out[i]
        out[i] = (m[0], m[1] - int(rng.integers(1, 30 * MS)), *m[2:])
    return out


def events_of(msgs: list, cfg) -> Events:
    """The arrays, as the offline shell builds them (a joint state naming some of our joints, or with
    another number of positions than names, is unusual)."""
    n, dims = cfg.n_joints, cfg.ground_truth.dims if cfg.ground_truth else 0
    kinds, rows, usual, targets = [], [], [], []
    tab = {k: [] for k in ("js_stamp", "js_pos", "js_vel", "sens_stamp", "sens_values", "sens_valid",
                           "gt_stamp", "gt_values", "gt_valid")}
    for m in msgs:
        ok = True
        if m[0] == "command":
            kind, row = COMMAND, len(targets)
            targets.append(m[2])
        elif m[0] == "js":
            names, pos, vel, stamp = m[2:]
            src = [names.index(nm) for nm in cfg.joint_names if nm in names]
            kind, row = (FOREIGN if not src else JOINTS), len(tab["js_stamp"])
            ok = len(src) in (0, n)
            tab["js_stamp"].append(stamp)
            tab["js_pos"].append(pos[src] if len(src) == n else np.zeros(n))
            tab["js_vel"].append(vel[src] if len(src) == n and len(vel) == len(pos) else np.full(n, np.nan))
        elif m[0] == "sens":
            kind, row = SENSATION, len(tab["sens_stamp"])
            tab["sens_stamp"].append(m[3])
            tab["sens_values"].append(m[2] if m[2] is not None else np.zeros(cfg.sensation_size, np.float32))
            tab["sens_valid"].append(m[2] is not None)
        else:
            kind, row = GROUND_TRUTH, len(tab["gt_stamp"])
            tab["gt_stamp"].append(m[3])
            tab["gt_values"].append(m[2][:dims])
            tab["gt_valid"].append(bool(np.isfinite(m[2][:dims]).all()))
        kinds.append(kind)
        rows.append(row)
        usual.append(ok)
    empty = Events.empty_tables(n, cfg.sensation_size, dims)
    tables = {k: (np.array(v, dtype=empty[k].dtype).reshape((-1, *empty[k].shape[1:])) if v else empty[k])
              for k, v in tab.items()}
    return Events(np.array(kinds, np.int8), np.array([m[1] for m in msgs], np.int64), np.array(rows, np.intp),
                  np.array(usual, bool), targets, **tables)


def feed_one(p: Pairer, m: tuple) -> None:
    if m[0] == "command":
        p.command(m[2], m[1])
    elif m[0] == "js":
        p.joint_state(m[2], m[3], m[4], m[5], m[1])
    elif m[0] == "sens":
        p.sensation(m[2], m[3], m[1])
    elif p.gt_dims:
        p.ground_truth(m[2], m[3], m[1])


def snapshot(p: Pairer) -> dict:
    """Everything the Pairer carries from one message to the next."""
    b = lambda a: None if a is None else np.asarray(a).tobytes()  # noqa: E731
    buf = lambda r: [(x.stamp_ns, b(x.values), x.nbytes) for x in r._q]  # noqa: E731
    s, m = p._sample, p._joints
    return {
        "counters": p.counters(), "now": p.now_ns, "phase": p._phase, "warnings": list(p.warnings),
        "watches": {k: (list(w._q), w._first, w.baseline, w.last, w.floor) for k, w in p.latency.items()},
        "merger": (m._stamp.tolist(), b(m._pos), b(m._vel), m._newest, list(m._pending), m.expired),
        "stamps": (p._sens_stamp, p._gt_stamp, p.last_sensation_arrival_ns), "pose": b(p.pose),
        "velocity": b(p.velocity), "obs": [None if o is None else (o[0], b(o[1]), b(o[2])) for o in (p._last_obs, p._prev_obs)],
        "buffers": (buf(p._sens), buf(p._gt)), "window": [(x[0], b(x[1]), b(x[2])) for x in p._win._w],
        "sample_state": (p._not_before, p._settled_arrival, p._command_arrival, p._scaled_ns, p._last_issue, p._wait_issue,
                         None if p._closest is None else (p._closest[0], b(p._closest[1]), b(p._closest[2]))),
        "sample": None if s is None else (s.index, b(s.target), b(s.motor), b(s.sensation), b(s.ground_truth),
                                          s.settled_stamp_ns, s.sensation_stamp_ns, s.failure, s.detail),
        "first_half": None if p._first_half is None else p._first_half.index,
        "failures": (p.consecutive_failures, dict(p.recent_failures), p.diagnosis()),
    }


def drain(p: Pairer, transitions: list, finished: list) -> None:
    for t in p.pop_transitions():
        transitions.append(tuple(None if a is None else a.tobytes() for a in (t.m_t, t.s_t, t.m_t1, t.s_t1, t.p_t, t.p_t1)))
    finished += [(s.index, s.failure, s.detail, s.settled_stamp_ns, s.sensation_stamp_ns) for s in p.finished]
    p.finished.clear()


@pytest.mark.parametrize("variant", sorted(VARIANTS))
@pytest.mark.parametrize("seed", [1, 2])
def test_the_batched_pairing_leaves_the_pairer_as_message_by_message_feeding(variant, seed):
    cfg = config(**VARIANTS[variant])
    msgs = [m for m in simulate(seed, velocities=variant.startswith("measured")) if m[0] != "gt" or cfg.ground_truth]
    ev = events_of(msgs, cfg)
    ref, got = Pairer(cfg), Pairer(cfg)
    ref_t, ref_f, got_t, got_f = [], [], [], []
    rng = np.random.default_rng(seed)
    cuts = sorted({0, len(msgs), *rng.integers(0, len(msgs), 12).tolist(),
                   *[i for i, m in enumerate(msgs) if m[0] == "command"][::7]})
    batched = 0
    for a, z in zip(cuts, cuts[1:]):
        for m in msgs[a:z]:
            feed_one(ref, m)
            drain(ref, ref_t, ref_f)
        part = Events(ev.kind[a:z], ev.arrival[a:z], ev.row[a:z], ev.usual[a:z].copy(), ev.targets,
                      **{k: getattr(ev, k) for k in Events.empty_tables(1, 1, 1)})
        batched += batch.feed(got, part, lambda i, a=a: feed_one(got, msgs[a + i]))
        drain(got, got_t, got_f)
        assert snapshot(got) == snapshot(ref), (a, z)
    ref.end(), got.end()
    drain(ref, ref_t, ref_f), drain(got, got_t, got_f)
    assert snapshot(got) == snapshot(ref)
    assert got_t == ref_t and got_f == ref_f
    c = ref.counters()
    # the session has what it is meant to: both paths ran, and every kind of outcome happened
    assert 0.5 * len(msgs) < batched < len(msgs)
    assert len(ref_t) > 5 and c["failed.preempted"] and c["failed.timeout"]
    assert c["failed.sensation_missing"] and c["failed.invalid_reading"]
    assert c["foreign_joint_states"] and c["rejected.joint_missing"] and c["rejected.invalid_joint_state"]
    if variant != "arrival_stamps_latency":      # stamps that can go backwards, and a sensor clock of its own
        assert c["rejected.stamp_backwards"] and c["rejected.zero_stamp"] and c["failed.clock_skew"]
        assert any("sensation latency" in w for w in ref.warnings)
    if cfg.ground_truth:
        assert c["failed.ground_truth_missing"]


class _Msg:
    def __init__(self, t: int, size: int, i: int) -> None:
        self.log_time_ns, self.message, self.i = t, b"x" * size, i


def _heap_order(msgs: list, window: int, bound: int) -> list:
    """The reorder window message by message, as the offline pairing ran it before blocks."""
    import heapq
    heap, out, held, newest = [], [], 0, None
    for seq, m in enumerate(msgs):
        newest = m.log_time_ns if newest is None else max(newest, m.log_time_ns)
        heapq.heappush(heap, (m.log_time_ns, seq, m))
        held += len(m.message)
        while heap and (heap[0][0] < newest - window or held > bound):
            first = heapq.heappop(heap)[2]
            held -= len(first.message)
            out.append(first.i)
    return out + [heapq.heappop(heap)[2].i for _ in range(len(heap))]


@pytest.mark.parametrize("late, big", [(0.0, False), (0.01, False), (0.0, True), (0.002, True)])
def test_the_block_reorder_gives_the_windows_order(monkeypatch, late, big):
    """Blocks sorted at once, and the message-by-message window from the first block that breaks its
    rule (a message later than the window, or more payload than it holds), give the order the
    window alone gives: equal log times in file order."""
    from sm_sim.ros import robot_bag
    monkeypatch.setattr(robot_bag, "REORDER_BLOCK", 64)
    rng = np.random.default_rng(int(late * 1000) + big)
    t = np.sort(rng.integers(0, 10**8, 5000)) // 10**4 * 10**4       # many equal times
    t = t + rng.integers(-3 * 10**5, 3 * 10**5, t.size) * (rng.random(t.size) < 0.1)   # within the window
    t = t - (rng.random(t.size) < late) * 3 * 10**6                  # later than the window
    sizes = rng.integers(1, 400 if big else 40, t.size)
    msgs = [_Msg(int(x), int(s), i) for i, (x, s) in enumerate(zip(t, sizes))]
    window, bound = 10**6, 40_000
    monkeypatch.setattr(robot_bag, "REORDER_NS", window)
    monkeypatch.setattr(robot_bag, "REORDER_BYTES", bound)
    got = [m.i for block in robot_bag._log_time_order(msgs) for m in block]
    assert got == _heap_order(msgs, window, bound)
    in_order = got == sorted(got, key=lambda i: (msgs[i].log_time_ns, i))
    if not big:                  # a message later than the window stays late; all else is in log-time order
        assert in_order == (not late)
