"""sm-reproduce on a Ray cluster (a local one, started by the run) gives the same per-trial
numbers as a local run with the same seed, writes the same files where it was started, and
resumes without sending finished parts again."""
from __future__ import annotations

import json

import pytest

ray = pytest.importorskip("ray", reason="Ray is the optional 'cluster' extra")

from sm_learner.experiment import reproduce as rp  # noqa: E402


def test_quick_case_on_a_local_ray_cluster_matches_the_local_run(tmp_path):
    local = rp.run(["discrete"], tmp_path / "local", mode="quick", progress=False, figures=False, jobs=1)
    on_ray = rp.run(["discrete"], tmp_path / "ray", mode="quick", progress=False, figures=False, jobs=2,
                    ray="local")
    for regime, v in local["discrete"]["regimes"].items():
        got = on_ray["discrete"]["regimes"][regime]
        assert got["Q_p_trials"] == v["Q_p_trials"], regime
        assert got["loss_trials"] == v["loss_trials"], regime
    for name in ("MTM.csv", "MM.csv", "MMT.csv", rp.FINAL.format("MMT"), rp.RESULT.format("MM")):
        assert (tmp_path / "ray" / "discrete" / name).exists(), name
    def curve(root):  # the history without its wall-clock column
        return [row.rsplit(",", 1)[0] for row in (root / "discrete" / "MMT.csv").read_text().splitlines()]
    assert curve(tmp_path / "ray") == curve(tmp_path / "local")
    assert "| discrete |" in (tmp_path / "ray" / "results.md").read_text()
    # a second call finds every part finished: nothing goes to the cluster (no Ray started)
    stamp = json.loads((tmp_path / "ray" / "discrete" / rp.RESULT.format("MTM")).read_text())["wall_s"]
    again = rp.run(["discrete"], tmp_path / "ray", mode="quick", progress=False, figures=False, ray="local")
    assert again["discrete"]["regimes"]["MTM"]["Q_p_trials"] == local["discrete"]["regimes"]["MTM"]["Q_p_trials"]
    assert json.loads((tmp_path / "ray" / "discrete" / rp.RESULT.format("MTM")).read_text())["wall_s"] == stamp
    assert not ray.is_initialized()


def test_a_bad_address_is_named(tmp_path, capsys):
    code = rp.main(["--quick", "--cases", "discrete", "--out", str(tmp_path), "--no-figures",
                    "--ray", "127.0.0.1:1"])
    assert code == 1
    assert "127.0.0.1:1" in capsys.readouterr().err
