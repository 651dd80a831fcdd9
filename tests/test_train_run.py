"""The one training run (sm_learner.run): its schedule rules, its resume policy, its evaluation
cadence and checkpoints, and that the three drivers (the learner node, sm-replay, a reproduce
part) train exactly as a Trainer driven by hand does."""
import csv
import time

import numpy as np
import pytest
import rclpy
import torch

from sm_learner import CheckpointError
from sm_learner.checkpoint import load_checkpoint_with_run
from sm_learner.data import ReplayBuffer
from sm_learner.history import ProbeHistory, read_history
from sm_learner.run import Schedule, TrainRun
from sm_learner.toyworld import ToyDiscreteWorld
from sm_learner.trainer import Trainer

NETWORK = dict(batch_size=32, dim_h=3, seed=4)


@pytest.fixture(autouse=True)
def one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def data():
    return ToyDiscreteWorld(1).collect("MMT", 2000, seed=1)


class Calls:
    """An Evaluation that remembers what it was asked."""

    def __init__(self):
        self.steps, self.opened, self.closed = [], [], 0

    def open(self, resumed_from):
        self.opened.append(resumed_from)

    def __call__(self, trainer, step, losses):
        assert step == trainer.step_count and losses.shape == (trainer.members,)
        self.steps.append(step)

    def close(self):
        self.closed += 1


def test_schedule_rules_and_refusals():
    assert Schedule(500, 100).decay_steps == 500 and not Schedule(500, 100).explicit_decay
    assert Schedule(500, 100, 200).decay_steps == 200 and Schedule(500, 100, 200).explicit_decay
    cfg = Schedule(500, 100).config(dim_h=5)
    assert (cfg.max_steps, cfg.lr_decay_steps, cfg.eval_every, cfg.dim_h) == (500, 500, 100, 5)
    for bad, field in (((0, 10), "steps=0"), ((10, 0), "eval_every=0"), ((10, 5, -1), "lr_decay_steps=-1"),
                       ((10.5, 5), "steps=10.5")):
        with pytest.raises(ValueError, match=field):
            Schedule(*bad)


def test_evaluations_at_the_first_every_and_last_step_and_checkpoints_with_the_run_record(tmp_path, data):
    calls, ckpt = Calls(), tmp_path / "c.pt"
    run = TrainRun.open(Schedule(250, 100), NETWORK, 3, 4, data, checkpoint=ckpt, identity={"case": "a"},
                        evaluation=calls, say=lambda t: None)
    run.run(data)
    run.close()
    assert calls.steps == [0, 100, 200, 250] and calls.opened == [None] and calls.closed == 1
    assert run.last_checkpoint_step == 250 and run.done
    trainer, record = load_checkpoint_with_run(ckpt)
    assert trainer.step_count == 250 and record["identity"] == {"case": "a"} and record["train_s"] > 0


def test_advance_never_passes_an_evaluation_and_equals_one_run(tmp_path, data):
    """A live source trains in small chunks between drains; the steps, the draws and the weights
    are those of one uninterrupted run."""
    whole = TrainRun.open(Schedule(230, 50), NETWORK, 3, 4, data, evaluation=Calls(), say=lambda t: None)
    whole.run(data)
    calls = Calls()
    chunked = TrainRun.open(Schedule(230, 50), NETWORK, 3, 4, data, evaluation=calls, say=lambda t: None)
    taken = []
    while not chunked.done:
        taken.append(chunked.advance(data, 7))
    chunked.finish()
    assert max(taken) == 7 and sum(taken) == 230 and chunked.advance(data, 7) == 0
    assert calls.steps == [0, 50, 100, 150, 200, 230]
    for a, b in zip(whole.trainer.params, chunked.trainer.params):
        torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_one_resume_policy(tmp_path, data):
    ckpt = tmp_path / "c.pt"
    quiet = dict(say=lambda t: None)
    with pytest.raises(CheckpointError, match="does not exist"):
        TrainRun.open(Schedule(100, 50), NETWORK, 3, 4, data, checkpoint=ckpt, resume="required", **quiet)
    warned = []
    run = TrainRun.open(Schedule(100, 50), NETWORK, 3, 4, data, checkpoint=ckpt, resume="if_present",
                        warn=warned.append, **quiet)
    assert run.resumed_from is None and "does not exist, starting from step 0" in warned[0]
    run.run(data)
    # the checkpoint continues a longer run; its decay (the whole first run's) is kept, with a warning
    warned.clear()
    longer = TrainRun.open(Schedule(150, 50), NETWORK, 3, 4, data, checkpoint=ckpt, resume="required",
                           warn=warned.append, **quiet)
    assert longer.resumed_from == 100 and longer.trainer.config.max_steps == 150
    assert longer.trainer.config.lr_decay_steps == 100 and "keeping its lr_decay_steps=100" in warned[0]
    # another network, another size of data, or another explicit decay: refused, naming the difference
    for network, dims, sched, why in ((dict(NETWORK, dim_h=2), (3, 4), Schedule(150, 50), "dim_h: checkpoint 3"),
                                      (NETWORK, (3, 5), Schedule(150, 50), "motor/sensation size"),
                                      (NETWORK, (3, 4), Schedule(150, 50, 150), "lr_decay_steps: checkpoint 100")):
        with pytest.raises(CheckpointError, match=why):
            TrainRun.open(sched, network, *dims, data, checkpoint=ckpt, resume="if_present", **quiet)
    # a cache (a reproduce part): another configuration starts afresh, saying why
    said = []
    fresh = TrainRun.open(Schedule(150, 50), NETWORK, 3, 4, data, checkpoint=ckpt, resume="if_matching",
                          identity={"transitions": 5}, say=said.append)
    assert fresh.resumed_from is None and "written for another configuration" in said[0]


def test_a_resumed_run_equals_the_uninterrupted_one_row_for_row(tmp_path, data):
    grid, pos = data.m_t[:50], data.m_t[:50, :2]     # any fixed grid and 'positions' pin the evaluations

    def run_to(steps, out, resume):
        run = TrainRun.open(Schedule(steps, 40, 200), NETWORK, 3, 4, data, checkpoint=out / "c.pt",
                            resume="if_present" if resume else "never",
                            evaluation=ProbeHistory({out / "h.csv": [(0, 0)]}, grid, pos), say=lambda t: None)
        run.run(data)
        run.close()

    run_to(200, tmp_path / "full", False)
    run_to(120, tmp_path / "cut", False)
    run_to(200, tmp_path / "cut", True)

    def rows(path):
        with open(path) as f:
            return [r[:-1] for r in csv.reader(f)]          # all but wall_s
    assert rows(tmp_path / "cut" / "h.csv") == rows(tmp_path / "full" / "h.csv")
    assert read_history(tmp_path / "full" / "h.csv")["step"].tolist() == [0, 40, 80, 120, 160, 200]


def test_replay_trains_as_a_trainer_driven_by_hand(tmp_path, data):
    """Pins sm-replay's history: the rows a hand-written loop over the Trainer produces (the
    normalisation on every transition, step 0 untrained, every eval_every steps, the last step)."""
    import sm_sim
    from sm_learner.data import TransitionData
    from sm_learner.experiment.replay import replay
    from test_replay import write_bag
    world = sm_sim.make_world("discrete", 0)
    batch = sm_sim.Exploration(world, "MMT", 0).collect(3000)
    bag = write_bag(tmp_path / "run.mcap", world, batch, rows=3000)
    replay([bag], tmp_path / "out", 130, seed=2, eval_every=50, members=2, progress=False, plots=False)
    got = read_history(tmp_path / "out" / "metrics.csv")

    d = TransitionData.from_batch(batch)
    tr = Trainer(Schedule(130, 50).config(batch_size=100, dim_h=3, activation="selu", seed=2), 3, 4, members=2)
    tr.fit_normalization([d, d])
    grid, pos = world.probe_grid()
    want = {"step": [], "member": [], "loss": [], "Q_p": []}

    def log(step, losses):
        for k, q in enumerate(tr.evaluate(grid, pos)):
            for key, v in (("step", step), ("member", k), ("loss", losses[k]), ("Q_p", q["Q_p"])):
                want[key].append(v)
    log(0, tr.last_loss)
    for n in (50, 50, 30):
        losses = tr.train([d, d], n_steps=n, progress=False)
        log(tr.step_count, losses)
    assert got["step"].tolist() == want["step"] and got["member"].tolist() == want["member"]
    np.testing.assert_array_equal(got["loss"], np.asarray(want["loss"], dtype=np.float64))
    np.testing.assert_array_equal(got["Q_p"], np.asarray(want["Q_p"], dtype=np.float64))


def test_learner_node_trains_as_a_trainer_driven_by_hand(tmp_path, data):
    """Pins the learner node: fed its warm-up in one message, it trains exactly the steps, draws
    and weights a Trainer on the same replay buffer does, and its checkpoint says so."""
    from sm_msgs_py import codecs
    from test_params import build, done, learner
    ckpt = tmp_path / "learner.pt"
    node = build(learner, "steps:=120", "eval_every:=50", "warmup:=2000", "batch_size:=32", "seed:=4",
                 f"checkpoint:={ckpt}")
    try:
        node.on_transitions(codecs.encode_transitions(data.m_t, data.s_t, data.m_t1, data.s_t1))
        deadline = time.monotonic() + 120
        while not node.done and time.monotonic() < deadline:
            time.sleep(0.05)
        assert node.done, node.waiting_for()
    finally:
        node.close()
        done(node)
    got, _ = load_checkpoint_with_run(ckpt)
    buf = ReplayBuffer(1_000_000, 3, 4, seed=4)
    buf.add(data.m_t, data.s_t, data.m_t1, data.s_t1)
    ref = Trainer(Schedule(120, 50).config(**dict(NETWORK, lr_start=1e-3, lr_end=1e-5, stop_loss=1e-8)), 3, 4)
    ref.fit_normalization(buf)
    ref.train(buf, n_steps=120, progress=False)
    assert got.step_count == ref.step_count == 120
    for a, b in zip(got.params, ref.params):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert rclpy.ok() is False
