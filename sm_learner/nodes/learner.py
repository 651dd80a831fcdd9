"""Learner node: trains the sensorimotor predictive network online from paired transitions.

The naive agent: it subscribes to the transitions and the probe motor grid only (never to
ground truth). Subscription callbacks just decode and queue; a training thread drains the
queue into a bounded replay buffer and runs the one :class:`sm_learner.trainer.Trainer`
code path (the same as offline replay and the sweep). The normalisation is fixed from the
first ``warmup`` transitions (the warm-up sample). Every ``eval_every`` steps it publishes
its status (step, loss, learning rate, buffer size) and then the encoding h of the probe
motor grid; it checkpoints there too when ``checkpoint`` is set, and ``resume`` restarts
from that file (weights, optimiser, schedule, normalisation, RNG state).
"""
from __future__ import annotations

import collections
import math
import os
import threading
import time

import numpy as np
import torch
from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Float32MultiArray, String

from sm_msgs_py import codecs, graph, topics
from sm_msgs_py.errors import ContractError
from sm_msgs_py.node import Latched, ParameterError, SmNode, run

from sm_learner.data import ReplayBuffer
from sm_learner.run import Schedule, TrainRun
from sm_learner.trainer import Trainer

SUBSCRIBED_TOPICS = (topics.TRANSITIONS.name, topics.PROBE_MOTOR.name, topics.WORLD_DESCRIPTION.name)


class LearnerNode(SmNode):
    def __init__(self) -> None:
        super().__init__(graph.ros_name("learner"))
        p = self.param
        self.steps = int(p("steps", 10000, "training steps in all (the paper: 2e6)", low=1))
        decay = int(p("lr_decay_steps", 0, "steps of the linear learning-rate decay (0: the whole run; the paper: "
                      "1e6 of 2e6)", low=0))
        self.network = dict(
            batch_size=int(p("batch_size", 100, "transitions per mini-batch", low=1, high=1_000_000)),
            lr_start=float(p("lr_start", 1e-3, "initial learning rate", low=0.0, high=10.0)),
            lr_end=float(p("lr_end", 1e-5, "final learning rate", low=0.0, high=10.0)),
            stop_loss=float(p("stop_loss", 1e-8, "stop when a mini-batch loss falls below this", low=0.0)),
            dim_h=int(p("dim_h", 3, "size of the motor encoding h", low=1, high=4096)),
            activation=str(p("activation", "selu", "selu | relu", choices=("selu", "relu"))),
            seed=int(p("seed", 0, "seed of the initial weights and of the mini-batch draws", low=0)),
        )
        self.capacity = int(p("buffer_capacity", 1_000_000, "replay buffer size (oldest transitions dropped)", low=1))
        self.warmup = int(p("warmup", 2000, "transitions received before the normalisation is fixed and training "
                            "starts", low=1))
        self.eval_every = int(p("eval_every", 250, "steps between two published encodings", low=1))
        self.schedule = Schedule(self.steps, self.eval_every, decay)
        self.checkpoint = str(p("checkpoint", "", "checkpoint file ('' = none)"))
        self.resume = bool(p("resume", False, "resume from the checkpoint file (an error when it does not exist)"))
        self.device = str(p("device", "", "torch device ('' = CUDA when present, else CPU)")) or None
        self.exit_when_done = bool(p("exit_when_done", False, "exit after the last step"))
        threads = int(p("torch_threads", 1, "torch CPU threads (1 avoids contention with the other nodes; "
                        "0 = torch's default)", low=0, high=1024))
        if self.warmup > self.capacity:
            raise ParameterError(self.get_name(), "warmup", self.warmup,
                                 f"must be <= buffer_capacity ({self.capacity}): training would never start")
        if self.resume and not self.checkpoint:
            raise ParameterError(self.get_name(), "resume", True, "needs a checkpoint file (checkpoint is '')")
        if self.resume and not os.path.isfile(self.checkpoint):
            raise ParameterError(self.get_name(), "checkpoint", self.checkpoint,
                                 "resume=true but the file does not exist (resume never silently trains from scratch)")
        if threads > 0:
            torch.set_num_threads(threads)
        self.torch_threads = torch.get_num_threads()  # what the Trainer keeps (0: torch's default)

        self.queue: collections.deque[codecs.Transitions] = collections.deque()
        self.motor_dim: int | None = None
        self.sensation_dim: int | None = None
        self.probe: np.ndarray | None = None
        self.world = Latched(self, topics.WORLD_DESCRIPTION.name)
        self.probe_input = Latched(self, topics.PROBE_MOTOR.name, np.array_equal)
        self._probe_candidates: list[np.ndarray] = []  # probe grids that came before the world description
        self.buffer: ReplayBuffer | None = None
        self.run: TrainRun | None = None
        self.received = 0
        self.source_published = 0  # transitions the source (simulator, bridge) reports published
        self.last_loss = float("nan")
        self.done = False
        self._rate = 0.0
        self._reported_step = -1
        self._encoded_step = -1  # the step of the last published encoding
        self._stop = threading.Event()
        # The executor's thread (callbacks, diagnostics timer) and the training thread share the
        # probe grid and the received count: both under this lock. The queue is a deque (atomic
        # append/popleft); the rejection counters have their own lock.
        self._lock = threading.Lock()

        self.pub_status = self.create_publisher(DiagnosticArray, topics.LEARNER_STATUS.name, topics.LEARNER_STATUS.qos)
        self.pub_encoding = self.create_publisher(Float32MultiArray, topics.ENCODING.name, topics.ENCODING.qos)
        self.create_subscription(String, topics.WORLD_DESCRIPTION.name,
                                 self.guarded(topics.WORLD_DESCRIPTION.name, self.on_world), topics.LATCHED_QOS)
        self.create_subscription(Float32MultiArray, topics.PROBE_MOTOR.name,
                                 self.guarded(topics.PROBE_MOTOR.name, self.on_probe), topics.LATCHED_QOS)
        self.create_subscription(Float32MultiArray, topics.TRANSITIONS.name,
                                 self.guarded(topics.TRANSITIONS.name, self.on_transitions), topics.STREAM_QOS)
        # the source's counters only (no ground truth): are transitions still on their way?
        self.create_subscription(DiagnosticArray, topics.SIMULATOR_STATUS.name,
                                 self.guarded(topics.SIMULATOR_STATUS.name, self.on_source_status),
                                 topics.SIMULATOR_STATUS.qos)
        self.thread = threading.Thread(target=self._train_loop, name="sm_learner_train", daemon=True)
        self.thread.start()

    # ------------------------------------------------------------------ subscriptions (never block)
    def on_world(self, msg: String) -> None:
        desc = codecs.decode_world_description(msg)
        if not self.world.offer(desc):
            return
        if self.motor_dim is None:
            self.motor_dim, self.sensation_dim = len(desc.joint_names), desc.sensation_size
        candidates, self._probe_candidates = self._probe_candidates, []
        for probe in candidates:  # first consistent one wins
            try:
                self._accept_probe(probe)
            except ContractError as exc:
                self.rejections.reject(topics.PROBE_MOTOR.name, exc, always=True)

    def on_probe(self, msg: Float32MultiArray) -> None:
        probe = codecs.decode_matrix(msg, "probe", "motor", self.motor_dim)
        if self.world.value is None and self.motor_dim is None:
            if len(self._probe_candidates) < 8:
                self._probe_candidates.append(probe)  # judged once the world description is here
            return
        self._accept_probe(probe)

    def _accept_probe(self, probe: np.ndarray) -> None:
        """A probe grid must fit the world description (motor size and ranges); the first that
        fits wins and a different later one is rejected (:class:`Latched`)."""
        if self.motor_dim is not None and probe.shape[1] != self.motor_dim:
            raise ContractError("layout.dim[motor].size", probe.shape[1], f"the motor has {self.motor_dim} components")
        desc = self.world.value
        if desc is not None:
            low, high = np.asarray(desc.motor_low), np.asarray(desc.motor_high)
            bad = (probe < low - 1e-6) | (probe > high + 1e-6)
            if bad.any():
                r, c = map(int, np.argwhere(bad)[0])
                raise ContractError(f"data[{r},{desc.joint_names[c]}]", float(probe[r, c]),
                                    f"outside the world's motor range [{low[c]}, {high[c]}]")
        if self.probe_input.offer(probe):
            with self._lock:
                self.probe = self.probe_input.value

    def on_transitions(self, msg: Float32MultiArray) -> None:
        batch = codecs.decode_transitions(msg, self.motor_dim, self.sensation_dim)
        if self.motor_dim is None:  # no world description (e.g. a real arm): the first batch fixes the sizes
            self.motor_dim, self.sensation_dim = batch.m_t.shape[1], batch.s_t.shape[1]
            candidates, self._probe_candidates = self._probe_candidates, []
            for probe in candidates:
                try:
                    self._accept_probe(probe)
                except ContractError as exc:
                    self.rejections.reject(topics.PROBE_MOTOR.name, exc, always=True)
        self.queue.append(batch)
        with self._lock:
            self.received += len(batch)

    def on_source_status(self, msg: DiagnosticArray) -> None:
        published = codecs.decode_metrics(msg).get("published")
        if published is not None and math.isfinite(published):
            self.source_published = max(self.source_published, int(published))

    def not_received(self) -> str:
        """'' when every transition the source reports published arrived; else what is missing:
        a remote learner whose link was down may reach its steps before the rest is resent."""
        with self._lock:
            behind = self.source_published - self.received
        if behind <= 0:
            return ""
        return (f"{behind} of the {self.source_published} transitions the source reports published were not "
                f"received (still unacknowledged, e.g. a link that was down): they were not trained on")

    # ------------------------------------------------------------------ training thread
    def _drain(self) -> None:
        while self.queue:
            b = self.queue.popleft()
            if self.buffer is None:
                self.buffer = ReplayBuffer(self.capacity, b.m_t.shape[1], b.s_t.shape[1], seed=self.network["seed"])
            self.buffer.add(b.m_t, b.s_t, b.m_t1, b.s_t1)

    @property
    def trainer(self) -> Trainer | None:
        return self.run.trainer if self.run is not None else None

    def _open_run(self) -> TrainRun:
        """The one training run (sm_learner.run): fresh, normalised on the warm-up sample, or the
        checkpoint's continued (resume=true: it must exist and belong to this configuration)."""
        log = self.get_logger()
        run = TrainRun.open(self.schedule, self.network, self.buffer.motor_dim, self.buffer.sensation_dim,
                            self.buffer, device=self.device, threads=self.torch_threads,
                            checkpoint=self.checkpoint or None, resume="required" if self.resume else "never",
                            evaluation=_Published(self), say=log.info, warn=log.warning)
        if run.resumed_from is None:
            log.info(f"normalisation fixed from {len(self.buffer)} warm-up transitions; "
                     f"training {self.steps} steps on {run.trainer.device}")
        return run

    def _train_loop(self) -> None:
        try:
            while not self._stop.is_set():
                self._drain()
                if self.run is None:
                    if self.buffer is not None and len(self.buffer) >= self.warmup:
                        self.run = self._open_run()
                        self.run.begin()          # publishes the first step's status and encoding
                    else:
                        time.sleep(0.01)
                    continue
                if self.run.done or self.run.step >= self.steps:
                    self._when_done()
                    time.sleep(0.05)
                    continue
                t0, step = time.perf_counter(), self.run.step
                if self.run.advance(self.buffer, 20) == 0:   # no progress possible: the trainer's own limit
                    self.steps = step
                    continue
                self._rate = (self.run.step - step) / max(time.perf_counter() - t0, 1e-9)
                self.last_loss = float(self.run.trainer.last_loss[0])
        except Exception as exc:  # a diverged loss, a checkpoint of another run, a bug: say so and fail
            self.get_logger().error(f"training stopped: {exc}")
            self.finish(1)

    def _when_done(self) -> None:
        """Once: the last step's status (done) and encoding, its checkpoint, the closing line; later,
        the final encoding for a probe grid that came only after the last step."""
        step = self.run.step
        if self.done:
            if self._encoded_step != step:
                self._publish_encoding()
            return
        self.done = True
        evaluated = self.run.last_eval_step == step
        self.run.finish()              # evaluates (the status says done) unless done at this step
        if evaluated:
            self._publish_status()
            if self._encoded_step != step:
                self._publish_encoding()
        missing = self.not_received()
        done = f"done: step {step}, loss {self.last_loss:.4g}, {self.received} transitions received"
        if missing:
            self.get_logger().warning(f"{done}; {missing}")
        else:
            self.get_logger().info(done)
        if self.exit_when_done:
            self.finish(0)

    def _report(self, losses: np.ndarray) -> None:
        """An evaluation: the status, then the probe grid's encoding."""
        self.last_loss = float(np.asarray(losses).reshape(-1)[0])
        probe = self._publish_status()
        self._publish_encoding(probe)

    def _publish_status(self) -> np.ndarray | None:
        """The status at the current step; returns the probe grid when it fits the motor."""
        tr = self.trainer
        step = tr.step_count
        self._reported_step = step
        with self._lock:
            received = self.received
            probe = self.probe
            if probe is not None and probe.shape[1] != tr.motor_dim:  # arrived before the sizes were known
                self.probe = None
        self.pub_status.publish(codecs.encode_metrics(
            {"step": step, "loss": self.last_loss, "lr": float(np.asarray(tr.lr()).reshape(-1)[0]),
             "buffer": len(self.buffer) if self.buffer is not None else 0, "received": received,
             "rejected": self.rejections.total,
             "gaps": self.sequences.gaps[self.resolve_topic_name(topics.TRANSITIONS.name)], "steps_per_s": self._rate,
             "done": int(self.done)},
            self.get_name(), stamp_ns=self.now_ns()))
        if probe is not None and probe.shape[1] != tr.motor_dim:
            self.rejections.reject(topics.PROBE_MOTOR.name, ContractError(
                "layout.dim[motor].size", probe.shape[1], f"the motor has {tr.motor_dim} components"))
            probe = None
        return probe

    def _publish_encoding(self, probe: np.ndarray | None = None) -> None:
        """The probe grid's encoding at the current step, once a probe grid is known (a grid that
        arrives after the last step still gets the final encoding: the evaluator's last metrics)."""
        if probe is None:
            with self._lock:
                probe = self.probe
        if probe is None or probe.shape[1] != self.trainer.motor_dim:
            return
        self.pub_encoding.publish(codecs.encode_matrix(self.trainer.encode(probe), "probe", "encoding"))
        self._encoded_step = self.trainer.step_count

    def counters(self) -> dict[str, float]:
        step = self.trainer.step_count if self.trainer is not None else 0
        with self._lock:
            received = self.received
        return {"received": received, "buffer": len(self.buffer) if self.buffer is not None else 0,
                "step": step, "queued": len(self.queue)}

    def waiting_for(self) -> str:
        if self.done:
            return ""
        if self.trainer is None:
            have = len(self.buffer) if self.buffer is not None else 0
            return f"transitions (warm-up {have + sum(len(b) for b in self.queue)}/{self.warmup})"
        if self.probe is None:
            return "probe grid (/sm/probe/motor): no encoding can be published"
        return ""

    def close(self) -> None:
        """Stop training and save the checkpoint, so an interrupted run can resume where it was."""
        self._stop.set()
        self.thread.join(timeout=10)
        missing = self.not_received()
        if missing:
            self.get_logger().warning(f"stopping at step {self.trainer.step_count if self.trainer else 0}: {missing}")
        if self.run is not None and not self.thread.is_alive():
            self.run.close()
            if self.checkpoint and self.run.step > 0:
                self.run.save()        # the current step: a resumed run continues where this one stopped
                self.get_logger().info(f"saved {self.checkpoint} at step {self.run.step}")


class _Published:
    """The learner's evaluation (sm_learner.run.Evaluation): its status and the encoding, published."""

    def __init__(self, node: LearnerNode):
        self.node = node

    def open(self, resumed_from: int | None) -> None:
        pass

    def __call__(self, trainer: Trainer, step: int, losses: np.ndarray) -> None:
        self.node._report(losses)

    def close(self) -> None:
        pass


def main() -> None:
    raise SystemExit(run(LearnerNode))


if __name__ == "__main__":
    main()
