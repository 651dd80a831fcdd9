"""sm_recorder: record project topics to a rosbag2 bag folder, as rosbag2 would (raw CDR, full schemas).

    python -m sm_msgs_py.nodes.recorder --ros-args -p output:=bags/run1 [-p topics:="[sm/transitions, /b]"]

``output`` is a folder (``run_0.mcap`` + ``metadata.yaml``, see :mod:`sm_msgs_py.bag`) or a
single ``.mcap`` file.

Every topic is subscribed raw (the CDR bytes are stored exactly as DDS delivered them, log time =
receive time, publish time = the publisher's source timestamp). Contract topics of a known type are
subscribed at start with the contract's QoS (transient local for latched topics, so they arrive even
when the recorder starts late). Topics whose type is only known at run time (/sm/sensation) are
found on the graph every 0.5 s and subscribed when they appear, with a QoS adapted to the offers.
SIGINT and SIGTERM stop it cleanly: the bag is completed with its summary and indexes.
Counters (messages written per topic, publishers matched, sequence gaps) go to /diagnostics
every second. Completeness: DDS sequence numbers tell, per topic and publisher, what was missed
before the first message and lost in between; :meth:`Recorder.close` writes that report into the
bag (MCAP metadata record ``sm_recorder``), so the bag says exactly what it does not hold. The
chunk in progress is flushed every ``flush_period`` s, so a SIGKILL loses at most that much.
"""
from __future__ import annotations

import datetime
import json
import os
import sys
import threading
import time
from typing import Any, Optional

from sm_msgs_py import ros_env

ros_env.configure()

from rclpy.node import Node  # noqa: E402
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402

from sm_msgs_py import bag, graph, topics  # noqa: E402
from sm_msgs_py.node import SmNode, run  # noqa: E402
from sm_msgs_py.reliability import topic_key  # noqa: E402

NODE_NAME = graph.ros_name("recorder")
DISCOVERY_PERIOD_S = 0.5
DIAGNOSTICS_PERIOD_S = 1.0


def default_output() -> str:
    stamp = datetime.datetime.now().strftime("%Y%m%d_%H%M%S")
    return os.path.join("bags", stamp)


def default_topics() -> list[str]:
    return [t.name for t in topics.ALL_TOPICS]


def _contract() -> dict[str, topics.Topic]:
    """Contract topics by their relative name."""
    return {t.name: t for t in topics.ALL_TOPICS}


def adapt_qos(offers: list[QoSProfile], depth: int = 1000) -> QoSProfile:
    """Request QoS compatible with every publisher offer (rosbag2's rule): reliable only if all
    offer reliable, transient local only if all offer it."""
    reliable = bool(offers) and all(o.reliability == ReliabilityPolicy.RELIABLE for o in offers)
    latched = bool(offers) and all(o.durability == DurabilityPolicy.TRANSIENT_LOCAL for o in offers)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def published_pending(node: Node, pending: set[str]) -> list[tuple[str, str, list[QoSProfile]]]:
    """(name, type, publisher offers) of the ``pending`` topics that now have a publisher on the graph
    (a topic with subscribers only waits, so the QoS can match its publisher's)."""
    out = []
    for name, types in node.get_topic_names_and_types():
        if name not in pending or not types:
            continue
        if len(types) > 1:
            node.get_logger().warning(f"{name} has several types {types}; taking {types[0]}")
        try:
            offers = [info.qos_profile for info in node.get_publishers_info_by_topic(name)]
        except Exception:  # noqa: BLE001 - graph query failures only delay the subscription
            offers = []
        if offers:
            out.append((name, types[0], offers))
    return out


class Recorder(SmNode):
    drain_s = 0.3  # after a stop, take what already arrived before the bag is closed

    def __init__(self) -> None:
        super().__init__(NODE_NAME, diagnostics_period=DIAGNOSTICS_PERIOD_S)
        self.output = str(self.param(
            "output", "", "bag folder to write, as ros2 bag record does (<output>/run_0.mcap and "
            "metadata.yaml, written at close); a path ending in .mcap writes that one file; '' (default): "
            "bags/<timestamp>")) or default_output()
        topics_wanted = list(self.param(
            "topics", default_topics(), "topic names to record (relative names resolve under this node's namespace); "
            "contract topics of a fixed type are subscribed at once, the others (e.g. sm/sensation) when they "
            "appear on the graph with their type"))
        flush_period = float(self.param("flush_period", 1.0, "seconds between two flushes of the chunk in progress "
                                        "(what a SIGKILL can lose)"))
        if SmNode.help_only is not None:
            return            # --help (and the parameter table): the declarations only, no bag opened
        if not self.output.strip():
            raise ValueError(f"{NODE_NAME}: parameter output={self.output!r}: must name a bag path (or be '')")
        # each wanted name as it is on the graph (namespace and remaps applied) -> the name asked for
        self.wanted = {self.resolve_topic_name(str(t)): str(t) for t in topics_wanted}
        if not self.wanted:
            raise ValueError(f"{NODE_NAME}: parameter topics=[]: nothing to record")
        if not flush_period > 0:
            raise ValueError(f"{NODE_NAME}: parameter flush_period={flush_period}: must be > 0")
        self.writer = bag.BagWriter(self.output)
        self.get_logger().info(f"recording {len(self.wanted)} topic(s) to {os.path.abspath(self.output)}")
        self._subs: dict[str, Any] = {}
        self._lock = threading.Lock()
        self._pending: set[str] = set()
        self.graph_publishers: dict[str, dict[str, str]] = {}  # topic -> {publisher gid (hex): node}
        contract = _contract()
        for resolved, asked in self.wanted.items():
            t = contract.get(asked.lstrip("/")) if not asked.startswith("/") else None
            if t is not None and t.type.count("/") == 2:
                self._subscribe(resolved, t.type, t.subscription_qos(1000), offered=t.qos)
            else:
                self._pending.add(resolved)
        self._discovery_timer = self.create_timer(DISCOVERY_PERIOD_S, self._discover)
        self._flush_timer = self.create_timer(flush_period, self._flush)
        if self._pending:
            self.get_logger().info(f"waiting for the type of {sorted(self._pending)} on the graph")

    # -- subscriptions
    def _offers(self, name: str) -> list[QoSProfile]:
        try:
            return [info.qos_profile for info in self.get_publishers_info_by_topic(name)]
        except Exception:  # noqa: BLE001 - graph query failures only cost the QoS metadata
            return []

    def _subscribe(self, name: str, type_name: str, qos: QoSProfile, offered: Optional[QoSProfile] = None) -> None:
        try:
            cls = bag.message_class(type_name)
        except (ImportError, AttributeError, ValueError) as exc:
            self.get_logger().error(f"{name}: cannot record type {type_name}: {exc}")
            return
        offers = self._offers(name)
        self.writer.add_topic(name, type_name, offers or [offered or qos])

        diag = bag.full_name(type_name) == "diagnostic_msgs/msg/DiagnosticArray"  # one stream per node name

        def callback(data: bytes, info: Any) -> None:  # two arguments: rclpy passes the message info
            recv = time.time_ns()
            sent = int(info.get("source_timestamp", 0) or 0) if isinstance(info, dict) else 0
            seq = info.get("publication_sequence_number") if isinstance(info, dict) else None
            lost = self.sequences.see(name, int(seq) if seq is not None else None, self._stream(data) if diag else None)
            if lost:
                self._note_publishers(name)  # who could have sent it: the graph at the moment of the gap
            if not self.writer.closed:
                self.writer.write_raw(name, data, recv, sent or recv)

        self._subs[name] = self.create_subscription(cls, name, callback, qos, raw=True)
        durability = "transient local" if qos.durability == DurabilityPolicy.TRANSIENT_LOCAL else "volatile"
        self.get_logger().info(f"recording {name} [{type_name}] ({durability})")

    def _note_publishers(self, name: str) -> None:
        """Remember every publisher the graph shows on ``name`` (node and gid): rclpy gives no
        publisher per sample, so a gap is judged against who was publishing."""
        try:
            infos = self.get_publishers_info_by_topic(name)
        except Exception:  # noqa: BLE001 - graph query failures only cost the attribution
            return
        seen = self.graph_publishers.setdefault(name, {})
        for info in infos:
            node = (info.node_namespace.rstrip("/") + "/" + info.node_name) if info.node_name else "?"
            seen[bytes(info.endpoint_gid).hex()] = node

    def _discover(self) -> None:
        for name in self._subs:
            self._note_publishers(name)
        if not self._pending:
            return
        for name, type_name, offers in published_pending(self, self._pending):
            self._pending.discard(name)
            self._subscribe(name, type_name, adapt_qos(offers))

    @staticmethod
    def _stream(data: bytes) -> Any:
        """Publishers of a DiagnosticArray topic (/diagnostics: every node) told apart by status name."""
        try:
            msg = bag.deserialize(data, "diagnostic_msgs/msg/DiagnosticArray")
            return msg.status[0].name if msg.status else ""
        except Exception:  # noqa: BLE001 - undecodable bytes are still recorded, as they came
            return None

    def _flush(self) -> None:
        if not self.writer.closed:
            self.writer.flush()

    def completeness(self) -> dict[str, Any]:
        """What the bag holds against what the publishers sent, per topic (from sequence numbers)."""
        per = self.sequences.as_dict()
        return {"recorded": dict(self.writer.counts), "per_topic": per,
                "missed_before_first": sum(v["missed_before_first"] for v in per.values()),
                "gaps": sum(v["gaps"] for v in per.values()), "pending_topics": sorted(self._pending),
                "by_publisher": {f"{t}|{k}": dict(c) for (t, k), c in self.sequences.by_stream.items()},
                "publishers": {t: dict(v) for t, v in self.graph_publishers.items()}}

    # -- counters
    def counters(self) -> dict[str, int]:
        counts = {f"written{t}": n for t, n in self.writer.counts.items()}
        for t, sub in self._subs.items():
            try:
                counts[topic_key("matched", t)] = sub.get_publisher_count()
            except Exception:  # noqa: BLE001
                pass
        # gaps and missed_before_first per topic: SmNode's reliability counters (same tracker)
        counts["messages_written"] = sum(self.writer.counts.values())
        counts["topics_recorded"] = len(self.writer.counts)
        counts["topics_pending"] = len(self._pending)
        return counts

    def close(self) -> None:
        """Complete the bag (summary, indexes); idempotent."""
        if not self.writer.closed:
            report = self.completeness()
            try:
                self.writer.add_metadata(NODE_NAME, {k: json.dumps(v) for k, v in report.items()})
            except ValueError:
                pass  # a signal closed the writer in between
            self.writer.close()
            if report["gaps"] or report["missed_before_first"]:
                self.get_logger().warning(
                    f"not recorded: {report['missed_before_first']} message(s) published before the recorder "
                    f"matched, {report['gaps']} lost in between (per topic in the bag's sm_recorder metadata)")
            total = sum(self.writer.counts.values())
            self.get_logger().info(f"closed {self.output}: {total} message(s) on {len(self.writer.counts)} topic(s)")


def main(args: Optional[list[str]] = None) -> int:
    return run(Recorder, args)


if __name__ == "__main__":
    sys.exit(main())
