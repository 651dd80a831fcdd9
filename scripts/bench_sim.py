#!/usr/bin/env python3
"""Transitions per second of Exploration.collect() for each world, beside baselines.

Baselines measured in the same run:
  * numpy: drawing the same number of uniform motor samples (2 per attempted pair) with numpy
    (an upper bound: what the batch path costs if sensing were free);
  * pymunk (arm worlds): a naive loop calling space.segment_query_first once per ray per
    command on a small sample, converted to valid transitions/s with the same discard rate.
Usage: bench_sim.py [--n N] [--regime MMT] [--seed 0] [--quick]
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import numpy as np

from sm_sim import Exploration, make_world


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        ncpu = len(os.sched_getaffinity(0))
    except AttributeError:
        ncpu = os.cpu_count()
    return f"{platform.system()} {platform.release()} | {cpu} | {ncpu} cpus usable | python {platform.python_version()} | numpy {np.__version__}"


def pymunk_naive_rate(world, n_cmd: int, valid_fraction: float, rng) -> float:
    """Valid transitions/s of a per-command, per-ray pymunk loop (validity via point queries)."""
    import pymunk
    motors = world.sample_motor(rng, n_cmd)
    trans = world.sample_translation(rng, n_cmd)
    t0 = time.perf_counter()
    for m, t in zip(motors, trans):
        q = world.sensor_position(m[None])[0] - t
        if abs(q[0]) >= world.half or abs(q[1]) >= world.half:
            continue
        if any(s.point_query(tuple(q)).distance <= 0 for s in world.space.shapes if not isinstance(s, pymunk.Segment)):
            continue
        for d in world.ray_dirs:
            world.pymunk_cast(q, d)
    dt = time.perf_counter() - t0
    commands_per_s = n_cmd / dt
    return commands_per_s / 2 * valid_fraction


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=None, help="valid transitions per world (default 200000, quick 5000)")
    ap.add_argument("--regime", default="MMT")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="tiny sizes (for tests)")
    args = ap.parse_args(argv)
    n = args.n or (5000 if args.quick else 200_000)
    n_naive = 50 if args.quick else 1000
    print(f"machine: {machine()}")
    print(f"regime {args.regime}, {n} valid transitions per world, seed {args.seed}")
    print(f"{'world':8s} {'collect tr/s':>13s} {'discard %':>9s} {'numpy draw tr/s':>16s} {'ratio':>7s} "
          f"{'pymunk naive tr/s':>18s} {'speed-up':>9s}")
    rng = np.random.default_rng(args.seed)
    for name in ("discrete", "arm", "arm_rgb"):
        w = make_world(name, args.seed)
        e = Exploration(w, args.regime, args.seed)
        e.collect(min(n, 2000))                        # warm-up
        t0 = time.perf_counter()
        b = e.collect(n)
        dt = time.perf_counter() - t0
        rate = n / dt
        t0 = time.perf_counter()
        w.sample_motor(rng, 2 * b.attempted)
        w.sample_translation(rng, 2 * b.attempted)
        base = n / (time.perf_counter() - t0)
        frac = n / b.attempted
        if name == "discrete":
            naive, speed = "-", "-"
        else:
            nv = pymunk_naive_rate(w, n_naive, frac, rng)
            naive, speed = f"{nv:18.0f}", f"{rate / nv:8.1f}x"
        print(f"{name:8s} {rate:13.0f} {100 * b.discarded / b.attempted:9.1f} {base:16.0f} "
              f"{rate / base:7.3f} {naive:>18s} {speed:>9s}")
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
