"""The figures of ``sm-reproduce`` (PNG; SVG beside when asked): per case its curves and, per
regime, the paper's Fig. 4 projection and Fig. 6 spread solutions; the long run's curves."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ...metrics import dissimilarities
from .cases import FINAL, Case

LONG_RUN_CURVES = (("MTM, translations up to ±12", "arm_long", "MTM"),
                   ("MTM, translations up to ±6", "arm_long_A6", "MTM"), ("MM", "arm_long", "MM"))


def figure_tasks(cases: list[Case], results: dict[str, dict], out: Path, fig_dir: Path,
                 svg: bool = False) -> list[tuple]:
    """(figure kind, args, kwargs) for every figure of the finished parts (SVGs of dense scatter
    plots weigh megabytes, so they are not made by default)."""
    tasks = []
    for c in cases:
        if c.name not in results:
            continue
        cdir = out / c.name
        done = [r for r in c.regimes if r in results[c.name]["regimes"]]
        tasks.append(("plot_curves", ({r: cdir / f"{r}.csv" for r in done}, fig_dir / f"{c.name}_curves.png"),
                      {"title": f"{c.name}: mean ± std over {c.trials} trials", "svg": svg}))
        if c.group == "main":
            for r in done:
                tasks.append(("projection", (cdir / FINAL.format(r), fig_dir, c.name, r), {"svg": svg}))
    long = {label: out / case / f"{r}.csv" for label, case, r in LONG_RUN_CURVES
            if case in results and (out / case / f"{r}.csv").exists()}
    if len(long) > 1:
        tasks.append(("plot_curves", (long, fig_dir / "arm_long_run_curves.png"),
                      {"title": "arm: the long run (MM never translates: one MM curve serves both amplitudes)",
                       "svg": svg}))
    return tasks


def projection_figure(final: Path, fig_dir: Path, name: str, regime: str, svg: bool = False) -> list[Path]:
    from ...plots import plot_paper_projection, plot_spread

    fin = np.load(final)
    q = dissimilarities(fin["h"][0], fin["positions"][0])
    files = [plot_paper_projection(fin["grid"][0], fin["h"][0], fin["positions"][0],
                                   fig_dir / f"{name}_projection_{regime}.png",
                                   title=f"{name} {regime}, trial 0: Q_p {q['Q_p']:.4f}, Q_h {q['Q_h']:.4f}", svg=svg)]
    if regime == "MMT":
        n = min(4, len(fin["h"]))
        files.append(plot_spread(list(fin["h"][:n]), list(fin["positions"][:n]),
                                 [f"trial {k}" for k in fin["trials"][:n]], fig_dir / f"{name}_spread_MMT.png",
                                 title=f"{name} MMT: several trials side by side (the paper's spread solutions)", svg=svg))
    return files


def _figure(task: tuple):
    from ...plots import plot_curves

    kind, args, kwargs = task
    return {"plot_curves": plot_curves, "projection": projection_figure}[kind](*args, **kwargs)


def make_figures(cases: list[Case], results: dict[str, dict], out: Path, fig_dir: Path, jobs: int = 1,
                 svg: bool = False) -> None:
    """Every figure of the finished parts; with ``jobs`` > 1 in that many worker processes (each
    in its own session, like the training parts)."""
    tasks = figure_tasks(cases, results, out, fig_dir, svg)
    if jobs <= 1 or len(tasks) <= 1:
        for t in tasks:
            _figure(t)
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    ctx = multiprocessing.get_context("fork")
    with ProcessPoolExecutor(max_workers=min(jobs, len(tasks)), mp_context=ctx, initializer=os.setsid) as pool:
        list(pool.map(_figure, tasks))
