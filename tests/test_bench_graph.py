"""The graph benchmark runs end to end in quick mode and loses no transition."""
import re
import subprocess
import sys

import pytest

from proc_util import REPO

pytestmark = pytest.mark.integration


def test_bench_graph_quick_loses_nothing(tmp_path):
    out = subprocess.run([sys.executable, "scripts/bench_graph.py", "--quick", "--log", str(tmp_path / "b.log")],
                         cwd=REPO, capture_output=True, text=True, timeout=400)
    assert out.returncode == 0, out.stdout + out.stderr
    lines = [l for l in out.stdout.splitlines() if "transitions/s" in l]
    assert len(lines) == 2, out.stdout
    for line in lines:
        assert "lost 0," in line and "rejected 0" in line, line
        sent = int(re.search(r"sent (\d+) commands", line).group(1))
        published = int(re.search(r"published (\d+)", line).group(1))
        assert sent == 2 * published  # the discrete world discards nothing
    assert "learner steps/s while receiving" in out.stdout
