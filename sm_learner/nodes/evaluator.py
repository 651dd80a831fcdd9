"""Evaluator node: measures how well the learner's encoding h matches the sensor position p.

It holds the ground truth the learner never sees (the probe grid's positions p), computes
Q_p and Q_h of each published encoding with :mod:`sm_learner.metrics`, and publishes them
with the learner's latest step and loss on ``/sm/metrics`` (DiagnosticArray), one log line
per evaluation. With ``publish_visualization`` (default on) each evaluation is also drawn, stamped
like its metrics message: the probe grid's h as a PointCloud2 coloured by p (frame sm_encoding, or
sm_encoding_pca for the first three principal components when dim_H > 3), and the paper's Fig. 4
projection panel (p, h affinely projected into P, a line between them) as a MarkerArray in sm_position.

Without ground truth (a real arm whose config names no position source: ``ground_truth`` false),
it still publishes each step's loss, with ``Q_available`` 0 and Q_p, Q_h NaN, and says once that
Q is unavailable; it never invents a value.
"""
from __future__ import annotations

import math

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Float32MultiArray
from visualization_msgs.msg import MarkerArray

from sm_msgs_py import codecs, graph, topics
from sm_msgs_py.errors import ContractError
from sm_msgs_py.node import Latched, SmNode, run

from sm_learner.metrics import dissimilarities, q_p
from sm_learner.visual import encoding_points, position_colours, projection_markers


class EvaluatorNode(SmNode):
    def __init__(self) -> None:
        super().__init__(graph.ros_name("evaluator"))
        self.log_every = int(self.param("log_every", 1, "log one summary line every N evaluations", low=1,
                                        on_change=lambda v: setattr(self, "log_every", int(v))))
        self.ground_truth = bool(self.param("ground_truth", True, "probe positions will come (false: a robot "
                                            "without a ground-truth source; loss only, Q unavailable)"))
        self.positions: np.ndarray | None = None
        self.status: dict[str, float] = {}
        self.evaluations = 0
        self.last_step = -1
        self.pending: np.ndarray | None = None
        self.visualize = bool(self.param("publish_visualization", True,
                                         "publish h as a PointCloud2 and its projection into P as a MarkerArray"))
        self.positions_input = Latched(self, topics.PROBE_POSITION.name, np.array_equal)
        self.degenerate = 0
        self.pub_metrics = self.create_publisher(DiagnosticArray, topics.METRICS.name, topics.METRICS.qos)
        if self.visualize:
            self.pub_cloud = self.create_publisher(PointCloud2, topics.ENCODING_CLOUD.name, topics.ENCODING_CLOUD.qos)
            self.pub_projection = self.create_publisher(MarkerArray, topics.PROJECTION_MARKERS.name,
                                                        topics.PROJECTION_MARKERS.qos)
        self.create_subscription(Float32MultiArray, topics.PROBE_POSITION.name,
                                 self.guarded(topics.PROBE_POSITION.name, self.on_positions), topics.LATCHED_QOS)
        self.create_subscription(DiagnosticArray, topics.LEARNER_STATUS.name,
                                 self.guarded(topics.LEARNER_STATUS.name, self.on_status),
                                 topics.LEARNER_STATUS.subscription_qos())
        self.create_subscription(Float32MultiArray, topics.ENCODING.name,
                                 self.guarded(topics.ENCODING.name, self.on_encoding),
                                 topics.ENCODING.subscription_qos())

    def on_positions(self, msg: Float32MultiArray) -> None:
        positions = codecs.decode_matrix(msg, "probe", "position").astype(np.float64)
        if positions.shape[0] < 2 or np.ptp(positions, axis=0).max() <= 0:
            raise ContractError("layout.dim[probe].size", positions.shape[0],
                                "a probe grid needs at least 2 distinct positions")
        if not self.positions_input.offer(positions):
            return  # the first consistent grid stays
        self.positions = self.positions_input.value
        if self.pending is not None and self._fresh_status():
            h, self.pending = self.pending, None
            self._evaluate(h)

    def on_status(self, msg: DiagnosticArray) -> None:
        self.status = codecs.decode_metrics(msg, required=("step", "loss"))
        if not self.ground_truth:
            self._loss_only()
            return
        if self.pending is not None and self.positions is not None and self._fresh_status():
            h, self.pending = self.pending, None
            self._evaluate(h)

    def _fresh_status(self) -> bool:
        """The learner publishes its status, then the encoding of that step; the two topics
        are not ordered, so an encoding that arrives first waits for its status."""
        return int(self.status.get("step", -1)) != self.last_step

    def on_encoding(self, msg: Float32MultiArray) -> None:
        h = codecs.decode_matrix(msg, "probe", "encoding").astype(np.float64)
        if not self.ground_truth:
            return  # the loss goes out with each status
        if self.positions is None or not self._fresh_status():
            self.pending = h  # evaluate once the ground truth and this step's status are here
            return
        self._evaluate(h)

    def _loss_only(self) -> None:
        step = int(self.status.get("step", -1))
        if step == self.last_step:
            return
        self.last_step = step
        values = {"step": step, "loss": float(self.status.get("loss", math.nan)), "Q_p": math.nan, "Q_h": math.nan,
                  "Q_available": 0}
        self.pub_metrics.publish(codecs.encode_metrics(values, self.get_name(), stamp_ns=self.now_ns()))
        if self.evaluations == 0:
            self.get_logger().warning("Q_p and Q_h unavailable: no ground truth (the robot config names no "
                                      "position source); publishing the loss only")
        self.evaluations += 1
        if self.evaluations % max(self.log_every, 1) == 0:
            self.get_logger().info(f"step {step:>8d}  loss {values['loss']:.4g}  Q unavailable")

    def _evaluate(self, h: np.ndarray) -> None:
        if h.shape[0] != self.positions.shape[0]:
            raise ContractError("layout.dim[probe].size", h.shape[0],
                                f"the probe grid has {self.positions.shape[0]} positions")
        try:
            q = dissimilarities(h, self.positions)
        except ValueError as exc:
            # A degenerate encoding (every probe encoded alike): Q_h is undefined (no spread in H),
            # Q_p still says how far h is from p. Published as NaN, counted, never raised.
            self.degenerate += 1
            self.get_logger().warning(f"degenerate encoding ({exc}); Q_h is NaN ({self.degenerate} so far)")
            q = {"Q_p": q_p(h, self.positions), "Q_h": math.nan}
        step = int(self.status.get("step", -1))
        loss = float(self.status.get("loss", math.nan))
        self.last_step = step
        values = {"step": step, "loss": loss, "Q_p": float(q["Q_p"]), "Q_h": float(q["Q_h"]), "Q_available": 1}
        stamp = self.now_ns()
        self.pub_metrics.publish(codecs.encode_metrics(values, self.get_name(), stamp_ns=stamp))
        if self.visualize:
            self._draw(h, values, stamp)
        self.evaluations += 1
        if self.evaluations % max(self.log_every, 1) == 0:
            self.get_logger().info(f"step {step:>8d}  loss {loss:.4g}  Q_p {values['Q_p']:.4f}  Q_h {values['Q_h']:.4f}")

    def _draw(self, h: np.ndarray, values: dict, stamp: int) -> None:
        """h in its space (coloured by p) and h projected into P beside p, stamped like the metrics."""
        points, pca = encoding_points(h)
        frame = topics.ENCODING_PCA_FRAME if pca else topics.ENCODING_FRAME
        self.pub_cloud.publish(codecs.encode_point_cloud(points, position_colours(self.positions), frame, stamp))
        label = f"step {values['step']}  Q_p {values['Q_p']:.4f}  Q_h {values['Q_h']:.4f}"
        specs, _ = projection_markers(h, self.positions, label)
        self.pub_projection.publish(codecs.encode_markers(specs, topics.POSITION_FRAME, stamp))

    def counters(self) -> dict[str, float]:
        return {"evaluations": self.evaluations, "degenerate": self.degenerate}

    def waiting_for(self) -> str:
        if self.positions is None:
            return "probe positions (/sm/probe/position)"
        if self.evaluations == 0:
            return "encodings (/sm/encoding) and the learner's status"
        return ""


def main() -> None:
    raise SystemExit(run(EvaluatorNode))


if __name__ == "__main__":
    main()
