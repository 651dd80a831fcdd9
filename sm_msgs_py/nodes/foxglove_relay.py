"""sm-foxglove: relay the graph's topics live to Foxglove over its WebSocket protocol.

    sm-foxglove --ros-args -p port:=8765          # then in Foxglove: Open connection > Foxglove WebSocket

The C++ ``foxglove_bridge`` has no wheel, so this node does its job for the project's topics with the
``foxglove-sdk`` package: every contract topic (visualization included) is subscribed raw, like the
recorder does, and each message is logged unchanged on a Foxglove channel with message encoding
``cdr`` and the same ``ros2msg`` schema the bags carry (:func:`sm_msgs_py.bag.message_definition`),
so Foxglove decodes the live graph exactly as it decodes a recorded bag. Topics whose type is known
only at run time (``/sm/sensation``) are found on the graph and added when they appear. The last
message of each transient-local (latched) topic is kept and sent again when a client subscribes, so a
viewer that connects late still gets the world description, the probe grids and the current pictures.
"""
from __future__ import annotations

import threading
import time
from typing import Any

import foxglove
from foxglove import Channel, Schema

from sm_msgs_py import bag, graph, topics
from sm_msgs_py.node import SmNode, run

from rclpy.qos import DurabilityPolicy  # noqa: E402  (after sm_msgs_py.node configured the ROS env)

from sm_msgs_py.nodes.recorder import adapt_qos, published_pending

DISCOVERY_PERIOD_S = 0.5


class FoxgloveRelay(SmNode):
    def __init__(self) -> None:
        super().__init__(graph.ros_name("foxglove"))
        host = str(self.param("host", "127.0.0.1", "address the WebSocket server binds to (127.0.0.1: this machine only)"))
        port = int(self.param("port", 8765, "WebSocket port (0: any free port, logged at start)", low=0, high=65535))
        self.wanted = [str(t) for t in self.param("topics", [t.name for t in topics.ALL_TOPICS],
                                                  "topic names to relay (default: every contract topic, resolved "
                                                  "under the node's namespace)")]
        self._lock = threading.Lock()
        self._channels: dict[str, Channel] = {}
        self._latched: dict[str, bytes] = {}
        self._latched_time: dict[str, int] = {}
        self._subs: dict[str, Any] = {}
        self.relayed = 0
        self.server = foxglove.start_server(name="sm-foxglove", host=host, port=port, server_listener=self)
        self.get_logger().info(f"Foxglove WebSocket server listening on ws://{host}:{self.server.port}")
        contract = {t.name: t for t in topics.ALL_TOPICS}
        self._pending: set[str] = set()
        for name in self.wanted:
            t = contract.get(name)
            resolved = self.resolve_topic_name(name)
            if t is not None and t.type.count("/") == 2:
                self._relay(resolved, t.type, t.subscription_qos(), latched=t.qos.durability == DurabilityPolicy.TRANSIENT_LOCAL)
            else:
                self._pending.add(resolved)
        self.create_timer(DISCOVERY_PERIOD_S, self._discover)

    # -- ROS side
    def _relay(self, name: str, type_name: str, qos: Any, latched: bool) -> None:
        """Relay the absolute topic ``name``: a Foxglove channel of the same name, a raw subscription."""
        schema = Schema(name=type_name, encoding=bag.SCHEMA_ENCODING,
                        data=bag.message_definition(type_name).encode("utf-8"))
        channel = Channel(name, message_encoding=bag.MESSAGE_ENCODING, schema=schema)
        with self._lock:
            self._channels[name] = channel

        def callback(data: bytes, _info: Any = None) -> None:
            now = time.time_ns()
            raw = bytes(data)
            if latched:
                with self._lock:
                    self._latched[name], self._latched_time[name] = raw, now
            channel.log(raw, log_time=now)
            self.relayed += 1

        self._subs[name] = self.create_subscription(bag.message_class(type_name), name, callback, qos, raw=True)

    def _discover(self) -> None:
        if not self._pending:
            return
        for name, type_name, offers in published_pending(self, self._pending):
            self._pending.discard(name)
            qos = adapt_qos(offers)
            self._relay(name, type_name, qos, latched=qos.durability == DurabilityPolicy.TRANSIENT_LOCAL)
            self.get_logger().info(f"relaying {name} [{type_name}]")

    # -- Foxglove side (ServerListener)
    def on_subscribe(self, client: Any, channel: Any) -> None:
        """A client subscribed: resend the last message of a latched topic (it was published before)."""
        with self._lock:
            raw = self._latched.get(channel.topic)
            ch = self._channels.get(channel.topic)
            stamp = self._latched_time.get(channel.topic)
        if raw is not None and ch is not None:
            threading.Timer(0.05, lambda: ch.log(raw, log_time=stamp)).start()

    def counters(self) -> dict[str, float]:
        return {"relayed": self.relayed, "channels": len(self._channels), "pending": len(self._pending)}

    def close(self) -> None:
        self.server.stop()


def main() -> None:
    raise SystemExit(run(FoxgloveRelay))


if __name__ == "__main__":
    main()
