"""Short real runs of the whole graph: MMT beats MTM, and the bag holds every topic, counted.

Two launcher runs on the discrete world (a few thousand steps each). Q_p under MMT must fall
clearly below Q_p under MTM; the MMT run's bag must hold every topic of the contract with the
message counts the run's own counters predict; and the bag must replay offline.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from sm_msgs_py import codecs, topics
from sm_msgs_py.bag import BagReader, bag_summary
from proc_util import run_launch, run_launches

pytestmark = pytest.mark.integration

TRANSITIONS, STEPS, EVAL_EVERY = 40000, 3000, 500


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("graph_science")
    out = {}
    for r in ("MMT", "MTM"):
        run = run_launch(base / r, "--exploration", r, "--transitions", str(TRANSITIONS), "--steps", str(STEPS),
                         "--seed", "0", "-p", f"learner.eval_every={EVAL_EVERY}", "--status-period", "5")
        assert run.returncode == 0, run.tail()
        out[r] = (base / r, run.summary)
    return out


def test_mmt_beats_mtm_through_the_graph(runs):
    q = {r: s["final"]["Q_p"] for r, (_, s) in runs.items()}
    for r, (_, s) in runs.items():
        assert s["status"] == "completed" and s["final"]["step"] == STEPS, s
        assert s["transitions"]["collected"] == TRANSITIONS and s["transitions"]["rejected"] == 0
        assert s["transitions"]["received_by_learner"] == TRANSITIONS
    assert q["MMT"] < 0.6 * q["MTM"], q
    assert q["MMT"] < 0.05, q


def test_bag_holds_every_topic_with_expected_counts(runs):
    run_dir, s = runs["MMT"]
    info = bag_summary(run_dir)
    assert info["indexed"] and not info["damaged"]
    counts = info["message_counts"]
    missing = {t.absolute for t in topics.ALL_TOPICS} - set(counts)
    assert not missing, missing
    assert counts[topics.WORLD_DESCRIPTION.absolute] == counts[topics.PROBE_MOTOR.absolute] == 1
    assert counts[topics.PROBE_POSITION.absolute] == 1
    commands = s["transitions"]["commands"]
    assert commands == 2 * TRANSITIONS  # the discrete world discards nothing
    assert counts[topics.MOTOR_COMMAND_BATCH.absolute] == commands // 100
    # one live echo per command message
    assert counts[topics.JOINT_STATES.absolute] == counts[topics.SENSATION.absolute] == commands // 100
    assert counts[topics.TRANSLATION.absolute] == counts[topics.TRANSITIONS.absolute]
    # one encoding and one evaluation per report: step 0, every EVAL_EVERY steps, and the final one
    reports = STEPS // EVAL_EVERY + 1
    assert counts[topics.ENCODING.absolute] >= reports and counts[topics.METRICS.absolute] == counts[topics.ENCODING.absolute]
    assert counts[topics.LEARNER_STATUS.absolute] >= counts[topics.ENCODING.absolute]
    # every transition row is in the bag, exactly once, with its ground-truth translation row
    rows = translation_rows = 0
    reader = BagReader(run_dir)
    for msg in reader.messages(topics=[topics.TRANSITIONS.absolute, topics.TRANSLATION.absolute]):
        if msg.topic == topics.TRANSITIONS.absolute:
            rows += len(codecs.decode_transitions(msg.message, 3, 4))
        else:
            translation_rows += len(codecs.decode_translations(msg.message)[0])
    assert rows == translation_rows == TRANSITIONS
    assert not reader.damaged


def test_recorded_bag_replays_offline(runs, tmp_path):
    from sm_learner.experiment.replay import replay

    run_dir, _ = runs["MMT"]
    result = replay([run_dir], tmp_path / "replay", steps=200, eval_every=100, progress=False,
                    plots=False, threads=1)
    assert result["transitions"] == TRANSITIONS and result["skipped_messages"] == 0 and not result["damage"]
    assert result["final_step"] == 200 and result["evaluated"] and result["probe_size"] == 125
    assert 0 < result["Q_p"] < 1 and np.isfinite(result["loss"])
    saved = json.loads((tmp_path / "replay" / "replay_summary.json").read_text())
    assert saved["final_step"] == 200


def test_learner_node_resumes_from_its_checkpoint(tmp_path):
    """A second run with resume=true continues the first run's schedule from its checkpoint."""
    ckpt = tmp_path / "shared_checkpoint.pt"

    def launch(run: str, steps: int, resume: bool) -> dict:
        out = run_launch(tmp_path / run, "--transitions", "5000", "--steps", str(steps), "--nodes",
                         "simulator,learner,explorer", "-p", f"learner.checkpoint={ckpt}",
                         "-p", f"learner.resume={'true' if resume else 'false'}", "-p", "learner.eval_every=100",
                         "-p", "learner.lr_decay_steps=600", timeout=300)
        assert out.returncode == 0, out.tail()
        return out.summary

    first = launch("first", 300, resume=False)
    assert first["final"]["step"] == 300 and ckpt.exists()
    from sm_learner.trainer import Trainer
    assert Trainer.load(ckpt).step_count == 300
    second = launch("second", 600, resume=True)
    assert second["final"]["step"] == 600
    log = (tmp_path / "second" / "logs" / "learner.log").read_text()
    assert "resumed from" in log and "at step 300" in log
    assert Trainer.load(ckpt).step_count == 600


@pytest.mark.parametrize("world, sensation_type, size", [("arm", "sensor_msgs/msg/LaserScan", 10),
                                                         ("arm_rgb", "sensor_msgs/msg/Image", 48)])
def test_arm_worlds_run_through_the_graph(tmp_path, world, sensation_type, size):
    """The arm worlds end to end: discarded pairs are counted, never published, and the bag's
    sensations have the world's type and size."""
    out = run_launch(tmp_path / "run", "--world", world, "--transitions", "3000", "--steps", "200", "--seed", "1",
                     "-p", "learner.eval_every=100", "-p", "learner.warmup=500",
                     *(["-p", "learner.dim_h=25"] if world == "arm_rgb" else []), timeout=300)
    assert out.returncode == 0, out.tail()
    s = out.summary
    t = s["transitions"]
    assert t["collected"] == 3000 and t["discarded"] > 0 and t["attempted"] == t["collected"] + t["discarded"]
    assert t["commands"] == 2 * t["attempted"] and t["received_by_learner"] == 3000
    assert s["final"]["step"] == 200 and 0 < s["final"]["Q_p"] < 1
    info = bag_summary(tmp_path / "run")
    assert info["types"][topics.SENSATION.absolute] == sensation_type
    reader = BagReader(tmp_path / "run")
    sensations = [codecs.decode_sensation(m.message) for m in reader.messages(topics=[topics.SENSATION.absolute])]
    assert sensations and all(v.shape == (size,) for v in sensations)
    rows = sum(len(codecs.decode_transitions(m.message, 3, size))
               for m in reader.messages(topics=[topics.TRANSITIONS.absolute]))
    assert rows == 3000  # discarded pairs never reach the data
    h = [codecs.decode_matrix(m.message, "probe", "encoding") for m in reader.messages(topics=[topics.ENCODING.absolute])]
    assert h[-1].shape == (512, 25 if world == "arm_rgb" else 3)


def test_split_run_two_launchers_one_domain(tmp_path):
    """The multi-machine recipe on one host: a learner-only launcher, and a robot-side launcher
    that waits for the remote learner, explores, and ends when that learner is done."""
    common = ["--transitions", "4000", "--steps", "300", "-p", "learner.eval_every=100", "-p", "learner.warmup=500",
              "--status-period", "5"]
    done = run_launches({"gpu": (tmp_path / "gpu", [*common, "--nodes", "learner"]),
                         "robot": (tmp_path / "robot", [*common, "--nodes", "simulator,evaluator,explorer",
                                                        "--wait-for", "learner"])},
                        domain="test", timeout=300)   # this test run's private domain, shared by both sides
    assert done["robot"].returncode == 0, done["robot"].tail()
    assert done["gpu"].returncode == 0, done["gpu"].tail()
    r, g = done["robot"].summary, done["gpu"].summary
    assert r["final"]["step"] == g["final"]["step"] == 300 and 0 < r["final"]["Q_p"] < 1
    # the learner may finish its 300 steps before the last batches arrive: it needs its warm-up at least
    assert r["transitions"]["collected"] == 4000 and 500 <= g["transitions"]["received_by_learner"] <= 4000
