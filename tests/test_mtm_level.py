"""scripts/mtm_level.py --quick: well-formed outputs, and the identities that hold at any size.

Why these claims: Q_p first fits an affine map H -> P, so any invertible affine image of m (h = m,
a random linear map of m) and h = (m1, m2) (m3 is orthogonal to p on the full factorial probe
grid) share one Q_p, which has a closed form; and the Trainer's step-0 evaluation is the untrained
network's encoding. Orderings between trained variants need the full run, so none is asserted.
"""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _closed_form_q_p_of_motor() -> float:
    """Q_p of h = m computed here by a plain least-squares fit over the 125 probe states."""
    k = np.arange(5.0)
    k1, k2, k3 = (a.ravel() for a in np.meshgrid(k, k, k, indexing="ij"))
    m = np.stack([k1 ** 2, k2 ** 2, k3, np.ones_like(k1)], 1)
    p = np.stack([k1, k2], 1)
    ph = m @ np.linalg.lstsq(m, p, rcond=None)[0]
    d = np.linalg.norm(p[:, None] - p[None], axis=-1)
    dh = np.linalg.norm(ph[:, None] - ph[None], axis=-1)
    return float(np.abs(dh - d).mean() / d.max())


def test_mtm_level_quick(tmp_path):
    out = tmp_path / "mtm"
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "mtm_level.py"), "--quick", "--seed", "3",
                        "--out", str(out)], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    res = json.loads((out / "mtm_level.json").read_text())
    png = out / "mtm_level.png"
    assert png.exists() and png.stat().st_size > 5_000
    trials = res["config"]["trials"]
    assert res["config"]["seeds"] == [3 + k for k in range(trials)]
    for group in ("baselines", "trained"):
        for name, v in res[group].items():
            for key in ("Q_p", "Q_h"):
                assert len(v[key]) == trials, name
                assert all(0 < x < 1 for x in v[key]), (name, key, v[key])
    assert len(res["trained"]) == 3      # the three m3 codings (quick: no long run)
    for name, v in res["trained"].items():
        h = v["history"]
        assert h["step"][0] == 0 and h["step"][-1] == v["steps"] == res["config"]["steps"]
        assert h["step"] == sorted(h["step"])
        assert np.array(h["Q_p"]).shape == (len(h["step"]), trials)
        assert h["Q_p"][-1] == v["Q_p"]

    expected = _closed_form_q_p_of_motor()
    assert abs(res["analytic"]["Q_p of h = m"] - expected) < 1e-12
    b = res["baselines"]
    for name in ("h = m (normalised)", "h = (m1, m2)", "h = random linear map of m"):
        assert np.allclose(b[name]["Q_p"], expected, rtol=0, atol=1e-9), name
    # a random linear map is not an isometry, so Q_h (measured in H) does move
    assert not np.allclose(b["h = random linear map of m"]["Q_h"], b["h = m (normalised)"]["Q_h"])
    # the Trainer's first evaluation is the untrained SELU network on the same coding
    for coding, words in (("today", "m3 in {0..4} (today)"), ("squared", "m3 in {0,1,4,9,16}"),
                          ("none", "no m3 (constant)")):
        run = next(v for k, v in res["trained"].items() if words in k)
        assert np.allclose(run["history"]["Q_p"][0], b[f"untrained SELU, {words}"]["Q_p"], atol=1e-6), coding
