"""``sm-reproduce``: the paper's grid of experiments, 10 trials per case, batched, resumable; and
the controls and ablations that decide what truly holds (``--cases ablations``).

It joins the world (:mod:`sm_sim`) and the method (:mod:`sm_learner`), so it lives in
``sm_learner/experiment/``. The package, one concern a module: :mod:`.cases` (the experiments
and their schedules), :mod:`.part` (one regime of one case: collect, train, its result file),
:mod:`.stats` (the tests behind the verdicts), :mod:`.report` (results.md), :mod:`.figures`,
:mod:`.parallel` (parts in child processes), :mod:`.cluster` (parts as Ray tasks) and :mod:`.plan`
(``--plan``: what the chosen cases will take on this machine, measured, before any runs).

Cases (``--cases`` picks some by name, or a group: ``main`` (the default), ``ablations``, ``all``):

* ``discrete``: the discrete world under MTM, MM and MMT;
* ``arm``: the arm in a room (10 distance sensors) under MTM, MM and MMT;
* ``arm_rgb_h25`` and ``arm_rgb_h3``: the arm with the 16-pixel RGB camera under MMT, dim_H 25 and 3;
* ``discrete_MTM_selu`` and ``discrete_MTM_relu``: the discrete world under MTM over a longer
  run, SELU against ReLU (the paper's Q_h overshoot);
* ``mujoco_arm`` and ``mujoco_arm_h8`` (beyond the paper, when the mujoco extra is installed): the
  3-D MuJoCo arm in a room under MTM, MM and MMT, dim_H 3 and 8;
* the ablations (:func:`.cases.ablation_cases`): translation amplitudes and objects within reach,
  the long run, the discrete world's coordinates, ReLU with SELU's initialisation, sensor noise.

Every (regime, trial) pair of a case is one member of one batched :class:`Trainer`, on its own
dataset. Trial k draws every random parameter again: world seed, exploration seed and learner
seed are all ``seed + k`` (so the three regimes of a trial explore the same room or grid).

Output (``--out``, default ``runs/reproduce``): per case ``<case>/<regime>.csv`` (history,
member = trial), ``<case>/result_<regime>.json``, ``<case>/final_<regime>.npz`` (probe grid,
positions and final encodings of every trial), a checkpoint while a part runs; figures under
``figures/`` and ``results.md`` over every finished case in ``--out``. A second call with the same
options resumes: finished parts are kept, an interrupted part continues from its last checkpoint.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import torch

from sm_msgs_py import signals

from ...trainer import Trainer  # noqa: F401 - tests patch Trainer.save through this name
from ..outputs import write_atomic, write_json
from .cases import CHECKPOINT, FINAL, PAPER, RESULT, Case, mujoco_available, schedule, select  # noqa: F401
from .figures import make_figures
from .parallel import Options, default_jobs, run_children
from .part import Progress, fmt_s, load_result, run_case
from .report import results_markdown
from .stats import mann_whitney_less, verdicts, wilcoxon_less  # noqa: F401

WALL_TIMES = "wall_times.json"


def merge_parts(parts: list[dict]) -> dict:
    """One case's result from its per-regime parts (times added: what the case cost)."""
    merged = dict(parts[0])
    merged["regimes"] = {r: v for p in parts for r, v in p["regimes"].items()}
    for k in ("collect_s", "train_s", "wall_s", "cpu_s"):
        merged[k] = round(sum(p.get(k, 0.0) for p in parts), 1)
    merged["parts"] = {"_".join(p["regimes"]): p["wall_s"] for p in parts}
    return merged


def finished(table: dict[str, Case], out: Path, seed: int) -> dict[str, dict]:
    """Every case of ``table`` with at least one finished part in ``out`` (config matching)."""
    results = {}
    for c in table.values():
        parts = [r for u in c.parts() if (r := load_result(u, out, seed)) is not None]
        if parts:
            results[c.name] = merge_parts(parts)
    return results


def _units(cases: list[Case], part: str | None) -> list[Case]:
    if not part:
        return [u for c in cases for u in c.parts()]
    if len(cases) != 1 or part not in cases[0].regimes:
        raise ValueError(f"part={part}: needs one case that has this regime")
    return [replace(cases[0], regimes=(part,))]


def _group(cases: list[Case]) -> str:
    groups = {c.group for c in cases}
    return {frozenset({"main"}): "main", frozenset({"ablation"}): "ablations"}.get(frozenset(groups), "main+ablations")


def run(case_names: list[str] | None = None, out: Path | str = "runs/reproduce", part: str | None = None,
        **options) -> dict:
    """Run (or resume) the chosen cases (``options``: the fields of :class:`.parallel.Options`);
    returns {case: result} for the cases chosen. Writes results.md over every finished case in
    ``out`` and the figures of the chosen ones (unless ``summary`` is false: a child of a
    parallel run leaves them to its parent)."""
    opts = Options(out=Path(out), **options)
    opts.out.mkdir(parents=True, exist_ok=True)
    table = schedule(opts.mode, opts.trials, opts.scale)
    cases = select(table, case_names)
    units = _units(cases, part)
    if part:
        opts = replace(opts, jobs=1, ray=None)  # one part runs here, never in children of its own
    prog = Progress(units, opts.progress)
    prog.say(f"{opts.mode} schedule, cases {', '.join(c.name for c in cases)}; output {opts.out}"
             + (f"; parts as tasks on the Ray cluster {opts.ray}" if opts.ray else
                f"; {opts.jobs} part(s) at a time in child processes" if opts.jobs > 1 else ""))
    try:
        if opts.ray:
            from .cluster import run_parts
            run_parts(units, opts.out, opts.seed, prog, opts.device, opts.resume, opts.ray, opts.gpus_per_part,
                      cpus=opts.jobs if opts.ray == "local" else None)
        elif opts.jobs > 1:
            run_children(units, opts)
        else:
            for u in units:
                run_case(u, opts.out, opts.seed, prog, opts.device, resume=opts.resume, threads=opts.threads or None)
    finally:
        results = finished(table, opts.out, opts.seed)
        if opts.summary:
            walls = _wall_times(opts.out, _group(cases), time.time() - prog.t0)
            write_atomic(opts.out / "results.md", results_markdown(list(table.values()), results, opts.mode,
                                                                   wall_s=walls, out_dir=opts.out))
            chosen = {c.name: results[c.name] for c in cases if c.name in results}
            if opts.figures and chosen:
                prog.say("figures ...")
                make_figures(cases, chosen, opts.out, opts.out / "figures", opts.jobs, opts.svg)
    prog.say(f"done in {fmt_s(time.time() - prog.t0)}; {opts.out / 'results.md'}")
    return {c.name: results[c.name] for c in cases if c.name in results}


def _wall_times(out: Path, group: str, seconds: float) -> dict[str, float]:
    """This invocation's wall time under its group (main / ablations), beside the others' last."""
    path = out / WALL_TIMES
    try:
        walls = json.loads(path.read_text())
    except (OSError, ValueError):
        walls = {}
    walls[group] = round(seconds, 1)
    write_json(path, walls, indent=1)
    return walls


def _print_plan(names: list[str] | None, args: argparse.Namespace, mode: str) -> int:
    """``--plan``: the chosen cases' cost here, measured, printed; nothing is run or written."""
    from .plan import plan, plan_text
    try:
        cases = select(schedule(mode, args.trials, args.scale), names)
    except ValueError as exc:
        print(f"sm-reproduce: {exc}", file=sys.stderr)
        return 2
    print("sm-reproduce --plan: measuring this machine's training rate for each network (about a second each) ...",
          file=sys.stderr, flush=True)
    try:
        p = plan(cases, Path(args.out), args.seed, args.jobs, args.device, seconds=0.2 if args.quick else 1.0,
                 resume=not args.fresh)
    except signals.Interrupted:
        print("sm-reproduce: interrupted", file=sys.stderr)
        return 130
    print(plan_text(p, mode))
    return 0


def parse_args(argv: list[str] | None) -> tuple[argparse.Namespace, argparse.ArgumentParser]:
    ap = argparse.ArgumentParser(
        prog="sm-reproduce",
        description="Reproduce the paper's experiments (discrete world and arm x MTM/MM/MMT, the RGB camera "
                    "at dim_H 25 and 3, SELU vs ReLU; 10 trials per case, batched; resumes when run again) and "
                    "the controls and ablations (--cases ablations).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--cases", default="", help="comma list of cases or groups (main, ablations, all; default "
                                                "main): " + ", ".join(schedule()))
    ap.add_argument("--paper", action="store_true", help="the paper's schedule: 2e6 steps, 3e6 transitions (GPU)")
    ap.add_argument("--quick", action="store_true", help="CI size: 2 trials, a few hundred steps")
    ap.add_argument("--trials", type=int, default=None, help="trials per case (default 10, the long run 5; quick: 2)")
    ap.add_argument("--scale", type=float, default=1.0, help="multiply every case's steps by this")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--device", default=None, help="torch device (default CUDA when present)")
    ap.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch's default)")
    ap.add_argument("--fresh", action="store_true", help="ignore finished cases and checkpoints in --out")
    ap.add_argument("--plan", action="store_true",
                    help="run nothing: measure this machine's training rate and print what the chosen cases "
                         "will take here (parts still to run, their work, the wall time with --jobs, the floor)")
    ap.add_argument("--no-figures", action="store_true")
    ap.add_argument("--svg", action="store_true", help="also write each figure as SVG (large: megabytes each)")
    ap.add_argument("--jobs", type=int, default=default_jobs(),
                    help="parts run at a time, each in its own process (default: the CPU cores this process may use)")
    ap.add_argument("--summary", default="all", choices=("all", "none"), help=argparse.SUPPRESS)
    ap.add_argument("--part", default=None, help=argparse.SUPPRESS)   # one regime of one case (--jobs child)
    ap.add_argument("--out", default="runs/reproduce")
    ap.add_argument("--ray", default=None, metavar="ADDRESS",
                    help="run the parts as tasks on this Ray cluster (HEAD:6379), or 'local' to start one here "
                         "(needs pip install '.[cluster]')")
    ap.add_argument("--ray-gpus", type=float, default=0.0, help="GPUs per part on the Ray cluster (e.g. 0.5)")
    return ap.parse_args(argv), ap


def main(argv: list[str] | None = None) -> int:
    signals.install()  # SIGINT/SIGTERM: a request the loops check (sm_msgs_py/signals.py)
    args, ap = parse_args(argv)
    if args.paper and args.quick:
        ap.error("--paper and --quick exclude each other")
    if not (math.isfinite(args.scale) and args.scale > 0):
        ap.error(f"--scale={args.scale}: must be a positive number")
    if args.jobs < 1:
        ap.error(f"--jobs={args.jobs}: must be at least 1")
    if args.trials is not None and args.trials < 2:
        ap.error(f"--trials={args.trials}: need at least 2 (the statistics compare trials)")
    if args.threads:
        torch.set_num_threads(args.threads)
    names = [n.strip() for n in args.cases.split(",") if n.strip()] or None
    mode = "paper" if args.paper else "quick" if args.quick else "default"
    if args.plan:
        return _print_plan(names, args, mode)
    try:
        run(names, args.out, part=args.part, mode=mode, seed=args.seed, trials=args.trials, device=args.device,
            resume=not args.fresh, figures=not args.no_figures, jobs=args.jobs, threads=args.threads,
            summary=args.summary == "all", scale=args.scale, svg=args.svg, ray=args.ray,
            gpus_per_part=args.ray_gpus)
    except ValueError as exc:
        print(f"sm-reproduce: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        print(f"sm-reproduce: {exc}", file=sys.stderr)
        return 1
    except signals.Interrupted:
        print("sm-reproduce: interrupted; run the same command again to resume", file=sys.stderr)
        return 130
    if args.summary == "all":
        print((Path(args.out) / "results.md").read_text())
    return 0
