"""sm-foxglove relays the graph to Foxglove: a WebSocket client connects, subscribes, decodes.

A simulator (world pictures on) and an evaluator (pictures switched off by its parameter) run as
processes with the relay, on 127.0.0.1 and a port the relay picks. The client speaks the Foxglove
WebSocket protocol: it reads the advertised channels (CDR, the bag's ros2msg schemas), subscribes to
the world picture and the latched world description, and decodes the binary messages it receives.
"""
from __future__ import annotations

import asyncio
import json
import re
import struct
import time

import pytest
import rclpy
import websockets
from rclpy.serialization import deserialize_message
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

from sm_msgs_py import codecs, topics
from sm_msgs_py.bag import message_definition
from proc_util import REPO, reap, start, wait_for

pytestmark = pytest.mark.integration

SUBPROTOCOL = "foxglove.sdk.v1"


def test_layout_file_is_current_and_names_contract_topics():
    """docs/foxglove_layout.json is what scripts/foxglove_layout.py writes from the contract."""
    import importlib.util
    spec = importlib.util.spec_from_file_location("foxglove_layout", REPO / "scripts" / "foxglove_layout.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    on_disk = json.loads((REPO / "docs" / "foxglove_layout.json").read_text())
    assert on_disk == mod.layout(), "docs/foxglove_layout.json is stale: run python scripts/foxglove_layout.py"
    panels = []

    def walk(node):
        if isinstance(node, dict):
            if node.get("type") == "panel":
                panels.append(node)
            for v in node.values():
                walk(v)
        elif isinstance(node, list):
            for v in node:
                walk(v)

    walk(on_disk)
    three_d = {p["config"]["followTf"]: set(p["config"]["topics"]) for p in panels if p["panelType"] == "ThreeDee"}
    assert three_d == {topics.WORLD_FRAME: {topics.WORLD_MARKERS.absolute}, topics.ENCODING_FRAME: {topics.ENCODING_CLOUD.absolute},
                       topics.POSITION_FRAME: {topics.PROJECTION_MARKERS.absolute}}
    plotted = [s["value"] for p in panels if p["panelType"] == "Plot" for s in p["config"]["paths"]]
    assert sorted(re.findall(r'key=="(\w+)"', " ".join(plotted))) == ["Q_h", "Q_p", "loss"]
    assert all(v.startswith(topics.METRICS.absolute + ".status[0].values") for v in plotted)


def node_cmd(module: str, **params) -> list[str]:
    args = ["-m", module, "--ros-args"]
    for k, v in params.items():
        args += ["-p", f"{k}:={v}"]
    return args


async def fetch(port: int, wanted: list[str], timeout: float = 30.0) -> tuple[dict, dict]:
    """Connect, wait until ``wanted`` topics are advertised, subscribe to them and collect one message
    of each: ({topic: channel advertisement}, {topic: payload bytes})."""
    channels: dict[str, dict] = {}
    received: dict[str, bytes] = {}
    by_sub: dict[int, str] = {}
    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL]) as ws:
        assert ws.subprotocol == SUBPROTOCOL
        deadline = time.monotonic() + timeout
        subscribed = False
        while len(received) < len(wanted):
            left = deadline - time.monotonic()
            assert left > 0, (sorted(channels), sorted(received))
            frame = await asyncio.wait_for(ws.recv(), left)
            if isinstance(frame, str):
                op = json.loads(frame)
                if op.get("op") == "advertise":
                    for ch in op["channels"]:
                        channels[ch["topic"]] = ch
            else:
                assert frame[0] == 1, frame[:1]                      # MessageData
                sub_id, _log_time = struct.unpack_from("<IQ", frame, 1)
                received.setdefault(by_sub[sub_id], frame[13:])
            if not subscribed and all(t in channels for t in wanted):
                subs = [{"id": i + 1, "channelId": channels[t]["id"]} for i, t in enumerate(wanted)]
                by_sub.update({s["id"]: t for s, t in zip(subs, wanted)})
                await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                subscribed = True
    return channels, received


def test_relay_serves_the_graph_to_a_foxglove_client(tmp_path):
    procs = [
        start(node_cmd("sm_sim.nodes.simulator", world="arm", exploration="MMT", seed=5, markers_keepalive=0.5),
              tmp_path / "sim.log"),
        start(node_cmd("sm_learner.nodes.evaluator", publish_visualization="false"), tmp_path / "evaluator.log"),
        start(node_cmd("sm_msgs_py.nodes.foxglove_relay", port=0), tmp_path / "relay.log"),
    ]
    try:
        log = tmp_path / "relay.log"
        assert wait_for(lambda: re.search(r"listening on ws://127\.0\.0\.1:(\d+)", log.read_text()), 60, 0.2), log.read_text()
        port = int(re.search(r"listening on ws://127\.0\.0\.1:(\d+)", log.read_text()).group(1))
        wanted = [topics.WORLD_MARKERS.absolute, topics.WORLD_DESCRIPTION.absolute]
        channels, received = asyncio.run(fetch(port, wanted))

        # every contract topic of a fixed type is advertised, as CDR with the bags' ros2msg schema
        for t in topics.ALL_TOPICS:
            if t.type.count("/") != 2:
                continue
            ch = channels[t.absolute]
            assert (ch["encoding"], ch["schemaName"], ch["schemaEncoding"]) == ("cdr", t.type, "ros2msg")
            assert ch["schema"] == message_definition(t.type)
        # the world picture decodes to the arm's room, in the world frame
        specs = codecs.decode_markers(deserialize_message(received[topics.WORLD_MARKERS.absolute], MarkerArray),
                                      topics.WORLD_FRAME)
        assert {"walls", "objects", "arm", "translation_label"} <= {s["ns"] for s in specs}
        # a latched topic published before the client came is sent to it on subscription
        desc = codecs.decode_world_description(deserialize_message(received[topics.WORLD_DESCRIPTION.absolute], String))
        assert desc.world == "arm" and desc.seed == 5

        # the evaluator's pictures are switched off by its parameter: no publisher on their topics
        rclpy.init()
        try:
            node = rclpy.create_node("test_foxglove_observer")
            assert wait_for(lambda: node.count_publishers(topics.METRICS.absolute) >= 1
                            and node.count_publishers(topics.WORLD_MARKERS.absolute) >= 1, 30)
            time.sleep(1.0)  # the rest of the evaluator's endpoints, had it created any
            assert node.count_publishers(topics.ENCODING_CLOUD.absolute) == 0
            assert node.count_publishers(topics.PROJECTION_MARKERS.absolute) == 0
            assert node.count_publishers(topics.WORLD_MARKERS.absolute) == 1
            node.destroy_node()
        finally:
            rclpy.try_shutdown()
    finally:
        reap(procs)
    assert "Traceback" not in (tmp_path / "relay.log").read_text()
