#!/usr/bin/env python3
"""Sensations per second of the mujoco_arm world, beside a naive per-sample MuJoCo loop, in one run.

  * batched: ``world.sense`` (vectorised kinematics and validity, one ``mj_multiRay`` per valid
    sample on one reused MjData, the room moved by shifting the sensor);
  * naive: ``world.naive_sense`` on the first samples of the same batch (per sample: move the
    room's mocap body, set qpos, ``mj_forward``, one ``mj_ray`` per ray);
  * collect: ``Exploration.collect`` valid transitions per second (discards included).
Both rays frames (base: fixed fan, tip: turning with the last link). Only ratios within one run
mean anything on a shared machine: the load average is printed beside the figures.
Usage: bench_mujoco.py [--n N] [--n-naive N] [--seed 0] [--quick]
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_sim import machine  # noqa: E402

from sm_sim import Exploration, make_world  # noqa: E402


def load() -> str:
    try:
        return "load average " + ", ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "load average unknown"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=None, help="samples for the batched path (default 50000, quick 2000)")
    ap.add_argument("--n-naive", type=int, default=None, help="samples for the naive loop (default 2000, quick 100)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="tiny sizes (for tests)")
    args = ap.parse_args(argv)
    n = args.n or (2000 if args.quick else 50_000)
    n_naive = min(n, args.n_naive or (100 if args.quick else 2000))
    import mujoco
    print(f"machine: {machine()} | mujoco {mujoco.__version__}")
    print(f"{load()} (before)")
    print(f"{'rays':5s} {'batched sens/s':>15s} {'naive sens/s':>13s} {'speed-up':>9s} {'valid %':>8s} "
          f"{'collect MMT tr/s':>17s} {'discard %':>9s}")
    for frame in ("base", "tip"):
        w = make_world("mujoco_arm", args.seed, ray_frame=frame)
        rng = np.random.default_rng(args.seed)
        m = w.sample_motor(rng, n)
        t = w.sample_translation(rng, n)
        w.sense(m[:200], t[:200])                                     # warm-up
        t0 = time.perf_counter()
        s, v = w.sense(m, t)
        fast = n / (time.perf_counter() - t0)
        t0 = time.perf_counter()
        s_ref, v_ref = w.naive_sense(m[:n_naive], t[:n_naive])
        naive = n_naive / (time.perf_counter() - t0)
        if not (np.array_equal(v[:n_naive], v_ref) and np.allclose(s[:n_naive][v_ref], s_ref[v_ref], atol=1e-5)):
            print("MISMATCH between the batched and the naive sensations", file=sys.stderr)
            return 1
        e = Exploration(w, "MMT", args.seed)
        k = max(n // 4, 100)
        t0 = time.perf_counter()
        b = e.collect(k)
        coll = k / (time.perf_counter() - t0)
        print(f"{frame:5s} {fast:15.0f} {naive:13.0f} {fast / naive:8.1f}x {100 * v.mean():8.1f} {coll:17.0f} "
              f"{100 * b.discarded / b.attempted:9.1f}")
        sys.stdout.flush()
    print(f"{load()} (after); {n} batched and {n_naive} naive samples per row, {w.n_rays} rays, "
          f"{len(w.objects)} objects (seed {args.seed})")
    print(f"robot (sm-mujoco-arm's physics, timestep {robot_timestep(w)} s): real-time factor "
          f"{robot_rtf(w, 2.0 if args.quick else 20.0, args.seed):.0f}x (babbling quintic moves, a scan every "
          f"20 ms; the node itself runs at 1x on its clock)")
    return 0


def robot_timestep(world) -> float:
    return float(world.model.opt.timestep)


def robot_rtf(world, sim_seconds: float, seed: int) -> float:
    """Simulated seconds per wall second of MujocoArmRobot under babbling 1 s quintic moves."""
    from sm_sim.worlds.mujoco_robot import MujocoArmRobot
    rng = np.random.default_rng(seed)
    robot = MujocoArmRobot(world)
    n = world.n_motors
    t0 = time.perf_counter()
    while robot.time < sim_seconds:
        robot.command(robot.time, [(1.0, world.sample_motor(rng, 1)[0], np.zeros(n), np.zeros(n))])
        end = robot.time + 1.5
        while robot.time < end:
            robot.advance(robot.time + 0.02)
            robot.scan()
    return robot.time / (time.perf_counter() - t0)


if __name__ == "__main__":
    raise SystemExit(main())
