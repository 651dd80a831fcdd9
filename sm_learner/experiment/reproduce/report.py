"""``results.md``: the paper's grid beside the paper's values (with the untrained network's values
and, where dim_H exceeds the position's dimension, Q_h on the leading principal components), the
hypotheses' verdicts, and the controls and ablations with theirs."""
from __future__ import annotations

import os
import platform

import numpy as np
import torch

from ...history import read_history
from .cases import LONG_RUN_FACTOR, PAPER, Case, mujoco_available
from .part import fmt_s
from .stats import ALPHA, HYPOTHESES, compare, mean_sd, regime_values, verdicts


def header(results: dict[str, dict], mode: str) -> list[str]:
    threads = sorted({int(r["torch_threads"]) for r in results.values() if r.get("torch_threads")})
    threads_text = (f"{'/'.join(map(str, threads))} torch thread(s) per part" if threads
                    else f"{torch.get_num_threads()} torch thread(s)")
    return [f"# Reproduction results ({mode} schedule)", "",
            f"Machine: {platform.node() or '?'}, {platform.platform()}, {os.cpu_count()} CPU core(s) visible, "
            f"torch {torch.__version__} ({threads_text}), device "
            f"{next(iter(results.values()))['device'] if results else '?'}.", "",
            "Mean ± sample standard deviation (ddof 1) over trials; every random parameter is redrawn per "
            "trial, and the regimes of one trial share its seed (the same room or grid, initialisation and "
            "batch order). Q_p and Q_h: the paper's equations on the full regular probe grid. *Untrained*: "
            "the same network at step 0, before any learning (what the affine fit alone gives: more "
            "coefficients at dim_H 25 fit more). *Q_h, top PCs*: Q_h of h projected onto its leading "
            "principal components over the probe grid, as many as p has dimensions (only where dim_H "
            "is above the paper's 3), beside the paper's Q_h, never instead.", ""]


def main_table(cases: list[Case], results: dict[str, dict]) -> tuple[list[str], list[str]]:
    lines = ["| case | regime | trials | steps | final loss | Q_p | Q_h | Q_h, top PCs | untrained Q_p / Q_h | "
             "the paper's loss / Q_p / Q_h | time |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    missing = []
    for c in cases:
        res = results.get(c.name)
        for r in c.regimes:
            if res is None or r not in res["regimes"]:
                missing.append(f"{c.name}/{r}")
                continue
            v = res["regimes"][r]
            paper = " / ".join(PAPER.get((c.name, r), ("—",) * 3))
            pc = mean_sd(v["Q_h_pc_trials"]) if v.get("Q_h_pc_trials") else "—"
            untrained = (f"{np.mean(v['Q_p_untrained_trials']):.3f} / {np.mean(v['Q_h_untrained_trials']):.3f}"
                         if v.get("Q_p_untrained_trials") else "—")
            lines.append(f"| {c.name} | {r} | {len(v['Q_p_trials'])} | {res['steps_done']:,} | "
                         f"{mean_sd(v['loss_trials'], '.3g')} | {mean_sd(v['Q_p_trials'])} | {mean_sd(v['Q_h_trials'])} | "
                         f"{pc} | {untrained} | {paper} | {fmt_s(res.get('parts', {}).get(r, res['wall_s']))} |")
    return lines, missing


def verdict_table(rows: list[dict]) -> list[str]:
    lines = ["| setup | hypothesis | trials | ratio of means | p (Mann-Whitney) | p (Wilcoxon, paired) | verdict |",
             "|---|---|---|---|---|---|---|"]
    for v in rows:
        pw = "—" if v["p_wilcoxon"] is None else f"{v['p_wilcoxon']:.2g}"
        lines.append(f"| {v['setup']} | {v['hypothesis']} | {v['n'][0]} vs {v['n'][1]} | {v['ratio']:.2f} | "
                     f"{v['p']:.2g} | {pw} | {'holds' if v['holds'] else 'NOT shown'} |")
    if not rows:
        lines.append("| — | no setup ran the regimes | | | | | |")
    return lines


def results_markdown(cases: list[Case], results: dict[str, dict], mode: str, alpha: float = ALPHA,
                     wall_s: dict[str, float] | float | None = None, out_dir=None) -> str:
    """The whole results.md over every finished case given (the paper's grid, then the ablations;
    ``out_dir``: where the histories are, for the long run's and the activations' curves)."""
    main = [c for c in cases if c.group == "main"]
    lines = header(results, mode)
    table, missing = main_table(main, results)
    lines += table
    done = [n for n in results if any(c.name == n for c in main)]
    lines += ["", "Time per case (collection + training, the sum of its regimes' parts; with --jobs the parts "
              "run at the same time, so the run's wall time is shorter): " + ", ".join(
                  f"{n} {fmt_s(results[n]['wall_s'])}" for n in done)
              + f"; total {fmt_s(sum(results[n]['wall_s'] for n in done))}.", ""]
    cpu = sum(results[n].get("cpu_s", 0.0) for n in done)
    if cpu:
        lines += [f"CPU time of the grid's parts: {fmt_s(cpu)} (what they cost the machine whatever ran beside "
                  f"them: on {os.cpu_count()} idle core(s) at best {fmt_s(cpu / max(1, os.cpu_count() or 1))} of wall time).", ""]
    walls = wall_s if isinstance(wall_s, dict) else ({"main": wall_s} if wall_s is not None else {})
    for group, s in walls.items():
        h, m = divmod(int(round(s / 60)), 60)
        lines += [f"Wall time of the run ({group}): {h}h{m:02d}m (the last invocation that ran these cases, "
                  "from its start to its last part; parts finished by an earlier invocation are not in it).", ""]
    if not mujoco_available():
        lines += ["The mujoco_arm cases (the 3-D arm, beyond the paper) did not run: `pip install '.[mujoco]'`.", ""]
    if missing:
        lines += [f"**Missing (not run or not finished): {', '.join(missing)}.**", ""]
    lines += [f"## Hypotheses (one-sided tests over the trials, significance level {alpha}; the verdict "
              "follows Mann-Whitney)", ""]
    lines += verdict_table(verdicts(results, alpha)) + [""]
    ablations = [c for c in cases if c.group == "ablation" and c.name in results]
    if ablations:
        lines += ablation_section(results, alpha, out_dir)
        missing = [c.name for c in cases if c.group == "ablation"
                   and set(results.get(c.name, {}).get("regimes", {})) != set(c.regimes)]
        if missing:   # a partial section says what it lacks: a missing row is not a passing one
            lines += [f"Missing controls and ablations (not run or not finished): {', '.join(missing)}.", ""]
    return "\n".join(lines)


# ------------------------------------------------------------------------------ ablations
AMPLITUDE_SETUPS = {  # (translations up to, clear_reach) -> {regime: case}; MM never translates
    ("±12", "on"): {"MTM": "arm", "MM": "arm", "MMT": "arm"},
    ("±9", "on"): {"MTM": "arm_A9", "MM": "arm", "MMT": "arm_A9"},
    ("±6", "on"): {"MTM": "arm_A6", "MM": "arm", "MMT": "arm_A6"},
    ("±12", "off"): {"MTM": "arm_open", "MM": "arm_open", "MMT": "arm_open"},
    ("±9", "off"): {"MTM": "arm_A9_open", "MM": "arm_open", "MMT": "arm_A9_open"},
    ("±6", "off"): {"MTM": "arm_A6_open", "MM": "arm_open", "MMT": "arm_A6_open"},
}
COORDINATE_SETUPS = {"x/10 (default)": "discrete", "integer": "discrete_integer", "[-1, 1]": "discrete_symmetric"}
NOISE_SETUPS = {"0 (default)": ("arm", "arm_rgb_h25"), "1 %": ("arm_noise1", "arm_rgb_h25_noise1"),
                "5 %": ("arm_noise5", "arm_rgb_h25_noise5")}


def _q(results, case: str, regime: str, key: str = "Q_p_trials") -> str:
    v = results.get(case, {}).get("regimes", {}).get(regime)
    return mean_sd(v[key]) if v and v.get(key) else "—"


def _three_regime_rows(label: str, setups: dict, results: dict, alpha: float) -> tuple[list[str], list[dict]]:
    """A table of MTM/MM/MMT Q_p per setting with both hypotheses' verdicts."""
    lines = [f"| {label} | MTM Q_p | MM Q_p | MMT Q_p | MM / MTM | Q_p(MM) < Q_p(MTM): p MW / Wilcoxon | "
             "Q_p(MMT) < Q_p(MM): p MW / Wilcoxon |", "|---|---|---|---|---|---|---|"]
    rows = []
    for name, setup in setups.items():
        q = regime_values(results, setup)
        if len(q) < 3:
            continue
        cells = []
        for a, b in HYPOTHESES:
            v = compare(name if isinstance(name, str) else " ".join(name), a, b, q[a], q[b], alpha)
            rows.append(v)
            pw = "—" if v["p_wilcoxon"] is None else f"{v['p_wilcoxon']:.2g}"
            cells.append(f"{v['p']:.2g} / {pw} ({'holds' if v['holds'] else 'NOT shown'})")
        title = name if isinstance(name, str) else ", clear_reach ".join(name)
        lines.append(f"| {title} | {mean_sd(q['MTM'])} | {mean_sd(q['MM'])} | {mean_sd(q['MMT'])} | "
                     f"{np.mean(q['MM']) / np.mean(q['MTM']):.2f} | {cells[0]} | {cells[1]} |")
    return (lines if rows else ["(not run)"]), rows


def _says(rows: list[dict], hypothesis: str) -> str:
    held = [r["setup"] for r in rows if r["hypothesis"] == hypothesis and r["holds"]]
    not_held = [r["setup"] for r in rows if r["hypothesis"] == hypothesis and not r["holds"]]
    if not held and not not_held:
        return f"{hypothesis}: not measured."
    if not not_held:
        return f"{hypothesis} holds in every setting ({len(held)})."
    return f"{hypothesis} holds in {', '.join(held) or 'none'}; NOT shown in {', '.join(not_held)}."


def curve_means(path, steps: list[int]) -> dict[int, float]:
    """The mean over members of Q_p at the given steps of a history (NaN where not logged)."""
    h = read_history(path)
    return {s: float(np.nanmean(h["Q_p"][h["step"] == s])) if np.any(h["step"] == s) else float("nan") for s in steps}


def long_run_rows(results: dict, out_dir, alpha: float) -> list[str]:
    """Q_p of MTM (±12 and ±6) and MM along the long run, and whether MM < MTM still holds."""
    from pathlib import Path
    out_dir = Path(out_dir)
    res = results.get("arm_long")
    if res is None:
        return []
    total = res["steps_done"]
    logged = np.unique(read_history(out_dir / "arm_long" / "MM.csv")["step"]) if (out_dir / "arm_long" / "MM.csv").exists() \
        else np.array([total])
    marks = sorted({int(logged[np.argmin(np.abs(logged - f))]) for f in (total / 8, total / 4, total / 2, total)})
    lines = ["| translations | regime | trials | " + " | ".join(f"Q_p at {s:,}" for s in marks) + " |",
             "|---|---|---|" + "---|" * len(marks)]
    curves = {}
    for label, case, regime in (("±12", "arm_long", "MTM"), ("±6", "arm_long_A6", "MTM"), ("any (MM never translates)", "arm_long", "MM")):
        path = out_dir / case / f"{regime}.csv"
        if case in results and path.exists():
            curves[(label, regime)] = curve_means(path, marks)
            n = len(results[case]["regimes"][regime]["Q_p_trials"])
            lines.append(f"| {label} | {regime} | {n} | " + " | ".join(f"{curves[(label, regime)][s]:.4f}" for s in marks) + " |")
    lines.append("")
    mm = curves.get(("any (MM never translates)", "MM"))
    for label in ("±12", "±6"):
        mtm = curves.get((label, "MTM"))
        if mm and mtm:
            ratios = ", ".join(f"{mm[s] / mtm[s]:.2f} at {s:,}" for s in marks)
            case = "arm_long" if label == "±12" else "arm_long_A6"
            v = compare(label, "MM", "MTM", results["arm_long"]["regimes"]["MM"]["Q_p_trials"],
                        results[case]["regimes"]["MTM"]["Q_p_trials"], alpha)
            lines.append(f"- Translations up to {label}: MM / MTM = {ratios}; at the end p {v['p']:.2g} (Mann-Whitney, "
                         f"{v['n'][0]} vs {v['n'][1]} trials: its smallest possible p is "
                         f"{1 / _choose(sum(v['n']), v['n'][0]):.2g}), ratio {v['ratio']:.2f}.")
    return lines + [""]


def _choose(n: int, k: int) -> int:
    from math import comb
    return comb(n, k)


def activation_rows(results: dict, out_dir) -> list[str]:
    """The discrete MTM long run: SELU, ReLU with PyTorch's default init, ReLU with SELU's init."""
    from pathlib import Path
    lines = ["| network | final Q_p | final Q_h | untrained Q_h | peak of the mean Q_h (step) | peak − final |",
             "|---|---|---|---|---|---|"]
    for label, case in (("SELU, Glorot init", "discrete_MTM_selu"), ("ReLU, PyTorch's default init", "discrete_MTM_relu"),
                        ("ReLU, Glorot init (as SELU)", "discrete_MTM_relu_glorot")):
        path = Path(out_dir) / case / "MTM.csv"
        if case not in results or not path.exists():
            continue
        h = read_history(path)
        steps = np.unique(h["step"])
        mean_qh = np.array([np.nanmean(h["Q_h"][h["step"] == s]) for s in steps])
        k = int(np.nanargmax(mean_qh))
        v = results[case]["regimes"]["MTM"]
        lines.append(f"| {label} | {mean_sd(v['Q_p_trials'])} | {mean_sd(v['Q_h_trials'])} | "
                     f"{np.mean(v['Q_h_untrained_trials']):.4f} | {mean_qh[k]:.4f} ({int(steps[k]):,}) | "
                     f"{mean_qh[k] - np.mean(v['Q_h_trials']):.4f} |")
    return lines + [""]


def ablation_section(results: dict, alpha: float, out_dir=None) -> list[str]:
    """The controls and ablations, each with its table and its verdict, computed from the results."""
    trials = sorted({len(v["Q_p_trials"]) for n, r in results.items() if n != "arm_long" and n != "arm_long_A6"
                     for v in r["regimes"].values()})
    lines = ["## Controls and ablations", "",
             f"{'/'.join(map(str, trials))} trials a row (the long run: as its table says), the grid's schedule; "
             f"verdicts at p < {alpha} (one-sided Mann-Whitney U, the paired Wilcoxon signed-rank test beside it). "
             "docs/reproduction.md says why each control is there and what it decides.", "",
             "### Translation amplitude and objects within reach (arm)", ""]
    amp, rows = _three_regime_rows("translations, clear_reach", AMPLITUDE_SETUPS, results, alpha)
    lines += amp + [""]
    open_mm = results.get("arm_open", {}).get("regimes", {}).get("MM")
    if open_mm:
        lines += [f"With clear_reach off, MM on the probe states it can visit (objects cover some of the reach "
                  f"disk, {np.mean(open_mm['visited_fraction']):.0%} visited): Q_p {mean_sd(open_mm['Q_p_visited_trials'])}.", ""]
    lines += ["- " + _says(rows, "Q_p(MM) < Q_p(MTM)"), "- " + _says(rows, "Q_p(MMT) < Q_p(MM)"), ""]
    if out_dir:
        lines += [f"### The long run: MTM and MM over {LONG_RUN_FACTOR}x the default schedule", ""] \
            + long_run_rows(results, out_dir, alpha)
    lines += ["### Discrete world: the polynomials' coordinates", ""]
    coords, rows = _three_regime_rows("coordinates", {k: {r: v for r in ("MTM", "MM", "MMT")}
                                                      for k, v in COORDINATE_SETUPS.items()}, results, alpha)
    lines += coords + ["", "- " + _says(rows, "Q_p(MM) < Q_p(MTM)"), "- " + _says(rows, "Q_p(MMT) < Q_p(MM)"), ""]
    if out_dir:
        lines += ["### Activation and initialisation (discrete world, MTM, the long schedule)", ""] + activation_rows(results, out_dir)
    lines += ["### Sensor noise (arm, beyond the paper)", ""]
    noise, rows = _three_regime_rows("noise (of the range)", {k: {r: v[0] for r in ("MTM", "MM", "MMT")}
                                                              for k, v in NOISE_SETUPS.items()}, results, alpha)
    lines += noise + ["", "- " + _says(rows, "Q_p(MM) < Q_p(MTM)"), "- " + _says(rows, "Q_p(MMT) < Q_p(MM)"), ""]
    rgb_rows = [f"| noise {label} | {_q(results, rgb, 'MMT')} | {_q(results, rgb, 'MMT', 'Q_h_trials')} | "
                f"{_q(results, rgb, 'MMT', 'Q_h_pc_trials')} |" for label, (_, rgb) in NOISE_SETUPS.items() if rgb in results]
    if rgb_rows:
        lines += ["| RGB camera, dim_H 25, MMT | Q_p | Q_h | Q_h, top PCs |", "|---|---|---|---|"] + rgb_rows
    return lines + [""]
