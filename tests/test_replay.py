"""Offline replay of recorded MCAP bags (sm_learner.experiment.replay / sm-replay)."""
import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

import sm_sim
from sm_msgs_py import codecs, topics
from sm_msgs_py.bag import BagWriter
from sm_sim.nodes.simulator import world_description
from sm_learner.data import TransitionData
from sm_learner.history import read_history
from sm_learner.experiment.replay import ReplayError, load_bags, main, replay
from sm_learner.trainer import TrainConfig, Trainer

N_TRANSITIONS, PER_MESSAGE = 5000, 100
STEPS, EVAL = 200, 50
FAST = dict(progress=False, plots=False)


@pytest.fixture(autouse=True)
def one_thread():
    # Small batches are faster on one thread, and the machine is shared.
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def sim():
    world = sm_sim.make_world("discrete", 0)
    batch = sm_sim.Exploration(world, "MMT", 0).collect(N_TRANSITIONS)
    return world, batch


def write_bag(path, world, batch, probe=True, world_desc=True, malformed_at=(), chunk_size=None, rows=None):
    rows = N_TRANSITIONS if rows is None else rows
    kw = {"chunk_size": chunk_size} if chunk_size else {}
    t = 1_000_000_000
    with BagWriter(path, **kw) as w:
        if world_desc:
            w.add_topic(topics.WORLD_DESCRIPTION.name, topics.WORLD_DESCRIPTION.type, topics.WORLD_DESCRIPTION.qos)
            w.write(topics.WORLD_DESCRIPTION.name, codecs.encode_world_description(world_description(world, "MMT")), t)
        if probe:
            pm, pp = world.probe_grid()
            w.write(topics.PROBE_MOTOR.name, codecs.encode_matrix(pm, "probe", "motor"), t)
            w.write(topics.PROBE_POSITION.name, codecs.encode_matrix(pp, "probe", "position"), t)
        w.add_topic(topics.TRANSITIONS.name, topics.TRANSITIONS.type, topics.TRANSITIONS.qos)
        for i, a in enumerate(range(0, rows, PER_MESSAGE)):
            sl = slice(a, a + PER_MESSAGE)
            msg = codecs.encode_transitions(batch.m_t[sl], batch.s_t[sl], batch.m_t1[sl], batch.s_t1[sl])
            if i in malformed_at:
                msg.layout.dim[2].size = msg.layout.dim[2].stride = 7   # s_t width breaks the contract
            w.write(topics.TRANSITIONS.name, msg, t + (i + 1) * 1000)
    return path


@pytest.fixture(scope="module")
def bag(sim, tmp_path_factory):
    world, batch = sim
    return write_bag(tmp_path_factory.mktemp("bags") / "run.mcap", world, batch)


def test_replay_trains_and_writes_outputs(bag, tmp_path):
    out = tmp_path / "out"
    s = replay([bag], out, STEPS, seed=0, eval_every=EVAL, progress=False)
    assert s["final_step"] == STEPS and s["transitions"] == N_TRANSITIONS
    assert s["skipped_messages"] == 0 and s["damage"] == [] and s["evaluated"]
    assert s["sizes_from"] == "world_description" and (s["motor_dim"], s["sensation_dim"]) == (3, 4)
    assert s["config"]["lr_decay_steps"] == STEPS and s["config"]["max_steps"] == STEPS  # node semantics
    for f in ("metrics.csv", "curves.png", "projection.png", "checkpoint.pt", "replay_summary.json"):
        assert (out / f).stat().st_size > 0, f
    on_disk = json.loads((out / "replay_summary.json").read_text())
    assert on_disk["final_step"] == STEPS and on_disk["seed"] == 0 and on_disk["bags"][0]["path"] == str(bag)
    assert 0 < on_disk["Q_p"] < 1 and 0 < on_disk["Q_h"] < 1 and np.isfinite(on_disk["loss"])
    h = read_history(out / "metrics.csv")
    assert h["step"].tolist() == list(range(0, STEPS + 1, EVAL))
    assert np.isfinite(h["Q_p"]).all() and np.isfinite(h["loss"][1:]).all()
    assert Trainer.load(out / "checkpoint.pt").step_count == STEPS


def test_transitions_used_equal_written_across_bags(sim, bag, tmp_path):
    world, batch = sim
    second = write_bag(tmp_path / "b2.mcap", world, batch, probe=False, world_desc=False, rows=1200)
    c = load_bags([bag, second])
    assert len(c.data) == N_TRANSITIONS + 1200
    np.testing.assert_array_equal(c.data.s_t1[:N_TRANSITIONS], batch.s_t1)
    np.testing.assert_array_equal(c.data.m_t[N_TRANSITIONS:], batch.m_t[:1200])
    assert [b["transitions"] for b in c.bags] == [N_TRANSITIONS, 1200]


def test_without_probe_still_trains_and_logs_loss(sim, tmp_path):
    world, batch = sim
    b = write_bag(tmp_path / "np.mcap", world, batch, probe=False, world_desc=False)
    s = replay(b, tmp_path / "out", 40, eval_every=20, progress=False)
    assert not s["evaluated"] and s["Q_p"] is None and s["sizes_from"] == "first message"
    h = read_history(tmp_path / "out" / "metrics.csv")
    assert h["step"].tolist() == [0, 20, 40] and np.isnan(h["Q_p"]).all() and np.isfinite(h["loss"][1:]).all()
    assert (tmp_path / "out" / "curves.png").exists() and not (tmp_path / "out" / "projection.png").exists()


def test_malformed_message_skipped_and_counted(sim, tmp_path):
    world, batch = sim
    b = write_bag(tmp_path / "bad.mcap", world, batch, malformed_at=(3, 17))
    with pytest.warns(UserWarning, match=r"layout\.dim\[s_t\]\.size"):
        s = replay(b, tmp_path / "out", 20, eval_every=10, **FAST)
    assert s["skipped_messages"] == 2 and s["transitions"] == N_TRANSITIONS - 2 * PER_MESSAGE
    assert [x["index"] for x in s["skipped"]] == [3, 17]
    assert {x["field"] for x in s["skipped"]} == {"layout.dim[s_t].size"}


def test_truncated_bag_gives_intact_prefix(sim, tmp_path):
    world, batch = sim
    b = write_bag(tmp_path / "cut.mcap", world, batch, chunk_size=16 * 1024)
    raw = b.read_bytes()
    b.write_bytes(raw[: len(raw) // 2])
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        s = replay(b, tmp_path / "out", 20, eval_every=10, **FAST)
    assert 0 < s["transitions"] < N_TRANSITIONS and s["transitions"] % PER_MESSAGE == 0
    assert len(s["damage"]) == 1 and s["damage"][0]["path"] == str(b) and s["damage"][0]["error"]
    assert s["bags"][0]["damaged"] and s["final_step"] == 20


def test_deterministic_for_a_seed(bag, tmp_path):
    a = replay(bag, tmp_path / "a", 60, seed=3, eval_every=30, **FAST)
    b = replay(bag, tmp_path / "b", 60, seed=3, eval_every=30, **FAST)
    c = replay(bag, tmp_path / "c", 60, seed=4, eval_every=30, **FAST)
    assert a["loss"] == b["loss"] and a["Q_p"] == b["Q_p"] and a["Q_h"] == b["Q_h"]
    assert c["loss"] != a["loss"]


def test_resume_equals_uninterrupted(bag, tmp_path, monkeypatch):
    full = replay(bag, tmp_path / "full", STEPS, seed=1, eval_every=EVAL, **FAST)
    # A crash after the checkpoint of step 100, at the evaluation of step 150 (before its checkpoint).
    import sm_learner.experiment.replay as rp
    real = rp._Progress.__call__

    def crash(self, trainer, step, *a, **k):
        if step == 150:
            raise RuntimeError("power cut")
        return real(self, trainer, step, *a, **k)

    monkeypatch.setattr(rp._Progress, "__call__", crash)
    with pytest.raises(RuntimeError, match="power cut"):
        replay(bag, tmp_path / "cut", STEPS, seed=1, eval_every=EVAL, **FAST)
    monkeypatch.setattr(rp._Progress, "__call__", real)
    res = replay(bag, tmp_path / "cut", STEPS, seed=1, eval_every=EVAL, resume=True, **FAST)
    assert res["resumed_from_step"] == 100 and res["final_step"] == STEPS
    assert res["loss"] == pytest.approx(full["loss"], rel=1e-6, abs=1e-9)
    assert res["Q_p"] == pytest.approx(full["Q_p"], rel=1e-6) and res["Q_h"] == pytest.approx(full["Q_h"], rel=1e-6)
    hf, hr = read_history(tmp_path / "full" / "metrics.csv"), read_history(tmp_path / "cut" / "metrics.csv")
    assert hr["step"].tolist() == hf["step"].tolist()            # no duplicate rows for the redone steps
    np.testing.assert_allclose(hr["loss"], hf["loss"], rtol=1e-6)


def test_ctrl_c_stops_between_steps_and_resumes_to_the_uninterrupted_run(bag, tmp_path, monkeypatch):
    """A stop request (Ctrl-C as sm_msgs_py.signals takes it) during the evaluation of step 120:
    training ends between two steps (the evaluation's checkpoint of step 120 is still written),
    the summary says interrupted, and the resumed run ends where an uninterrupted one does."""
    from sm_msgs_py import signals
    import sm_learner.experiment.replay as rp
    full = replay(bag, tmp_path / "full", STEPS, seed=1, eval_every=20, **FAST)
    real = rp._Progress.__call__
    stop = signals.install()

    def ctrl_c(self, trainer, step, *a, **k):
        if step == 120:
            stop.request()
        return real(self, trainer, step, *a, **k)

    monkeypatch.setattr(rp._Progress, "__call__", ctrl_c)
    try:
        cut = replay(bag, tmp_path / "cut", STEPS, seed=1, eval_every=20, **FAST)
    finally:
        stop.restore()
    assert cut["interrupted"] and cut["final_step"] == 120 and cut["checkpoint_step"] == 120, cut
    monkeypatch.setattr(rp._Progress, "__call__", real)
    res = replay(bag, tmp_path / "cut", STEPS, seed=1, eval_every=20, resume=True, **FAST)
    assert res["resumed_from_step"] == 120 and res["final_step"] == STEPS and not res["interrupted"]
    assert res["loss"] == pytest.approx(full["loss"], rel=1e-6, abs=1e-9)
    # A checkpoint of another configuration is refused, naming the difference.
    with pytest.raises(Exception, match="dim_h"):
        replay(bag, tmp_path / "cut", STEPS, seed=1, dim_h=2, eval_every=EVAL, resume=True, **FAST)


def test_same_as_trainer_directly(sim, bag, tmp_path):
    world, batch = sim
    n = 120
    s = replay(bag, tmp_path / "out", n, seed=5, eval_every=40, **FAST)
    data = TransitionData.from_batch(batch)
    tr = Trainer(TrainConfig(lr_decay_steps=n, max_steps=n, seed=5, eval_every=40), 3, 4)
    tr.fit_normalization(data)
    losses = tr.train(data, n_steps=n, progress=False)
    assert s["loss"] == float(losses[0])
    q = tr.evaluate(*world.probe_grid())[0]
    assert s["Q_p"] == q["Q_p"] and s["Q_h"] == q["Q_h"]


def test_members_batched(bag, tmp_path):
    s = replay(bag, tmp_path / "out", 40, seed=2, members=3, eval_every=20, **FAST)
    assert s["members"] == 3 and s["seeds"] == [2, 3, 4] and len(s["Q_p_members"]) == 3
    assert s["Q_p"] == pytest.approx(np.mean(s["Q_p_members"])) and s["Q_p_std"] > 0
    solo = replay(bag, tmp_path / "solo", 40, seed=3, eval_every=20, **FAST)   # member 1 alone
    assert s["loss_members"][1] == pytest.approx(solo["loss"], rel=1e-5)


def test_cli_errors_name_the_path(sim, tmp_path, capsys):
    world, _ = sim
    missing = tmp_path / "nope.mcap"
    assert main([str(missing), "--out", str(tmp_path / "o"), "--steps", "5"]) == 2
    assert str(missing) in capsys.readouterr().err
    other = tmp_path / "other.mcap"
    with BagWriter(other) as w:
        w.write(topics.WORLD_DESCRIPTION.name, codecs.encode_world_description(world_description(world, "MMT")), 1)
    assert main([str(other), "--out", str(tmp_path / "o"), "--steps", "5"]) == 2
    err = capsys.readouterr().err
    assert str(other) in err and "/sm/transitions" in err
    with pytest.raises(ReplayError, match="/sm/transitions"):
        load_bags([other])


def test_script_wrapper(bag, tmp_path):
    out = tmp_path / "o"
    r = subprocess.run([sys.executable, "scripts/replay.py", str(bag), "--out", str(out), "--steps", "10",
                        "--eval-every", "5", "--no-plots", "--quiet", "--threads", "1"],
                       capture_output=True, text=True, timeout=60, cwd=str(Path(__file__).parents[1]))
    assert r.returncode == 0, r.stderr
    assert json.loads((out / "replay_summary.json").read_text())["final_step"] == 10
