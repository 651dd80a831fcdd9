"""The picture and benchmark scripts run and produce real output."""
import re
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def test_plot_worlds_writes_pngs(tmp_path):
    out = tmp_path / "pics"
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "plot_worlds.py"), "--out", str(out), "--seed", "3"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    import matplotlib.image as mpimg
    for name in ("discrete_seed3.png", "arm_seed3.png", "arm_rgb_seed3.png"):
        p = out / name
        assert p.exists() and p.stat().st_size > 10_000
        img = mpimg.imread(p)
        assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 200
        assert np.unique(img.reshape(-1, img.shape[2])[:, :3], axis=0).shape[0] > 50   # not blank


def test_bench_quick_runs_and_reports_rates():
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "bench_sim.py"), "--quick"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "machine:" in r.stdout and "cpus" in r.stdout
    for name in ("discrete", "arm", "arm_rgb"):
        line = next(l for l in r.stdout.splitlines() if l.startswith(name + " "))
        rate = float(line.split()[1])
        assert rate > 0
    assert re.search(r"^arm .*x$", r.stdout, re.M)
