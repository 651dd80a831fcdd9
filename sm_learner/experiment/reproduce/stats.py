"""The statistics behind the verdicts: one-sided Mann-Whitney U over the trials, and beside it the
paired Wilcoxon signed-rank test (the regimes of one trial share its seed: the same room or grid,
the same initialisation and batch order), both exact; means with the sample standard deviation."""
from __future__ import annotations

import numpy as np

HYPOTHESES = (("MM", "MTM"), ("MMT", "MM"))
ALPHA = 0.01


def mann_whitney_less(x, y) -> float:
    """One-sided Mann-Whitney U p-value for 'x tends to be smaller than y' (exact for small samples)."""
    from scipy.stats import mannwhitneyu

    return float(mannwhitneyu(np.asarray(x, float), np.asarray(y, float), alternative="less", method="exact").pvalue)


def wilcoxon_less(x, y) -> float | None:
    """One-sided paired Wilcoxon signed-rank p-value for 'x - y tends to be negative', trial by
    trial (exact); None when the samples are not paired (different lengths) or all equal."""
    from scipy.stats import wilcoxon

    x, y = np.asarray(x, float), np.asarray(y, float)
    if len(x) != len(y) or len(x) < 2 or np.all(x == y):
        return None
    return float(wilcoxon(x, y, alternative="less", method="exact").pvalue)


def mean_sd(v, fmt: str = ".4f") -> str:
    """'mean ± sd' with the sample standard deviation (ddof 1; 0 for a single value)."""
    v = np.asarray(v, float)
    sd = v.std(ddof=1) if len(v) > 1 else 0.0
    return f"{v.mean():{fmt}} ± {sd:{fmt}}"


def compare(name: str, a: str, b: str, qa, qb, alpha: float = ALPHA) -> dict:
    """The verdict on 'Q_p(a) < Q_p(b)' in one setup: both tests, the ratio of means; it holds
    when the Mann-Whitney test says so at ``alpha`` (the headline; Wilcoxon is shown beside)."""
    p = mann_whitney_less(qa, qb)
    return {"setup": name, "hypothesis": f"Q_p({a}) < Q_p({b})", "p": p, "p_wilcoxon": wilcoxon_less(qa, qb),
            "n": (len(qa), len(qb)), "ratio": float(np.mean(qa) / np.mean(qb)), "holds": p < alpha}


def regime_values(results: dict[str, dict], setup: dict[str, str], key: str = "Q_p_trials") -> dict[str, list]:
    """``setup`` maps a regime to the case that holds it (a regime may come from another case:
    MM never translates, so the amplitude ablations take their MM from the ±12 case)."""
    out = {}
    for regime, case in setup.items():
        res = results.get(case)
        if res is not None and regime in res["regimes"]:
            out[regime] = res["regimes"][regime][key]
    return out


def verdicts(results: dict[str, dict], alpha: float = ALPHA,
             setups: dict[str, dict[str, str]] | None = None) -> list[dict]:
    """Q_p(MM) < Q_p(MTM) and Q_p(MMT) < Q_p(MM) in each setup that has the regimes. ``setups``:
    name -> {regime: case}; default: every case that ran all three regimes itself."""
    if setups is None:
        setups = {n: {r: n for r in ("MTM", "MM", "MMT")} for n in ("discrete", "arm", "mujoco_arm", "mujoco_arm_h8")}
    rows = []
    for name, setup in setups.items():
        q = regime_values(results, setup)
        for a, b in HYPOTHESES:
            if a in q and b in q:
                rows.append(compare(name, a, b, q[a], q[b], alpha))
    return rows
