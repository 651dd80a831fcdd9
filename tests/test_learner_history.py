"""History CSV and plots."""
import numpy as np

from sm_learner import TrainConfig, Trainer
from sm_learner.history import History, read_history
from sm_learner.plots import plot_curves, plot_projection
from sm_learner.toyworld import ToyDiscreteWorld


def test_history_roundtrip_and_append(tmp_path):
    path = tmp_path / "h.csv"
    with History(path) as h:
        h.log(10, 0, 0.5, 0.1, 0.2, 1e-3)
        h.log(10, 1, 0.4)
    with History(path) as h:  # append keeps earlier rows, no second header
        h.log(20, 0, 0.3, 0.05, 0.1, 9e-4)
    d = read_history(path)
    assert d["step"].tolist() == [10, 10, 20] and d["member"].tolist() == [0, 1, 0]
    np.testing.assert_allclose(d["loss"], [0.5, 0.4, 0.3])
    assert np.isnan(d["Q_p"][1]) and d["Q_p"][2] == 0.05


def test_training_callback_and_plots(tmp_path):
    w = ToyDiscreteWorld(0)
    data = [w.collect("MMT", 1000, seed=0), w.collect("MM", 1000, seed=1)]
    tr = Trainer(TrainConfig(batch_size=32, eval_every=5), 3, 4, members=2, seeds=[0, 1])
    tr.fit_normalization(data)
    grid, pos = w.probe_grid()
    path = tmp_path / "run" / "history.csv"
    with History(path) as hist:
        tr.train(data, 20, callback=hist.callback(grid, pos), progress=False)
    d = read_history(path)
    assert d["step"].tolist() == [5, 5, 10, 10, 15, 15, 20, 20]
    assert np.isfinite(d["Q_p"]).all() and np.isfinite(d["lr"]).all()
    png = plot_curves({"MMT": path, "MM": d}, tmp_path / "curves.png")
    assert png.stat().st_size > 1000 and png.read_bytes()[:4] == b"\x89PNG"
    png2 = plot_projection(tr.encode(grid)[0], pos, tmp_path / "proj.png", title="MMT")
    assert png2.stat().st_size > 1000
