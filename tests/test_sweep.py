"""The reproduction sweep runs in quick mode and writes its histories, table and pictures."""
import json
import subprocess
import sys

from proc_util import REPO


def test_reproduce_quick_writes_results(tmp_path):
    out = subprocess.run([sys.executable, "scripts/reproduce.py", "--quick", "--worlds", "discrete,arm",
                          "--out", str(tmp_path), "--threads", "1"], cwd=REPO, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    for world in ("discrete", "arm"):
        res = json.loads((tmp_path / world / "results.json").read_text())
        assert set(res["regimes"]) == {"MTM", "MM", "MMT"}
        for r, v in res["regimes"].items():
            assert 0 <= v["Q_p"][0] < 1 and v["loss"][0] > 0
            assert (tmp_path / world / f"{r}.csv").read_text().count("\n") >= 3
            assert (tmp_path / world / f"projection_{r}.png").stat().st_size > 5000
        assert (tmp_path / world / "curves.png").stat().st_size > 5000
    table = (tmp_path / "results.md").read_text()
    assert table.count("| discrete |") == 3 and table.count("| arm |") == 3
