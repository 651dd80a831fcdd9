"""sm-play BAG: republish a bag's topics onto the graph, the way ``ros2 bag play`` does.

``sm-play BAG [--topics T ...] [--rate R] [--loop]``. BAG is one .mcap file or a rosbag2 folder
(metadata.yaml and *.mcap, played in name order). Each topic is published with the QoS the bag
recorded for it (``offered_qos_profiles``: reliable only if every recorded offer was, transient
local likewise), the CDR bytes exactly as stored, in log-time order; header stamps inside the
messages stay as recorded (the robot bridge pairs on those).

* ``--rate R`` (default 1): R times real time, by log time. ``--rate 0``: as fast as the
  subscribers take it, losing nothing: on a reliable topic it never has more messages
  unacknowledged than half the smallest queue (depth) among the matched subscriptions, waiting
  for their acknowledgements. An acknowledged message sits in the subscriber's queue: a callback
  slower than the player can still see a KEEP_LAST queue overwritten (the contract's subscribers
  keep 1000 and only decode and queue). A best-effort topic has no acknowledgement;
  a best-effort subscriber (a sensor-data subscription) may drop messages under load, which is its
  contract: play sensor streams at ``--rate 1``.
* it waits (``--wait`` seconds, default 10) until every played topic has a subscriber, and says
  which have none when it starts without them.
* ``--loop`` plays again until Ctrl-C (stamps then go back in time: the bridge counts that).
* ``--clock`` also publishes ``/clock`` (``rosgraph_msgs/Clock``) from the bag's log times, at
  least every 10 ms of log time and before each message: nodes run with ``use_sim_time:=true``
  then time out on the bag's clock, whatever ``--rate``.
* a topic of a command type (``JointTrajectory``, ``Float64MultiArray``: what a ros2_control
  controller moves an arm on) is refused unless ``--allow-commands``: replaying a robot session
  would otherwise drive the real arm.
"""
from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any, Optional, Sequence

import yaml

from . import ros_env
from .bag import bag_files


_RELIABILITY = {"reliable": "RELIABLE", "1": "RELIABLE", "best_effort": "BEST_EFFORT", "2": "BEST_EFFORT"}
# the types a controller moves an arm on: never replayed onto a live graph unless asked
COMMAND_TYPES = ("trajectory_msgs/msg/JointTrajectory", "std_msgs/msg/Float64MultiArray")
_DURABILITY = {"transient_local": "TRANSIENT_LOCAL", "1": "TRANSIENT_LOCAL", "volatile": "VOLATILE", "2": "VOLATILE"}


def recorded_qos(text: str) -> dict[str, Any]:
    """The publisher QoS to replay a topic with, from its ``offered_qos_profiles`` metadata
    (rosbag2's YAML list, names or enum numbers): {"reliable", "transient_local", "depth"}."""
    try:
        offers = yaml.safe_load(text) if text else []
    except yaml.YAMLError:
        offers = []
    offers = [o for o in offers or [] if isinstance(o, dict)] if isinstance(offers, list) else []
    if not offers:
        return {"reliable": True, "transient_local": False, "depth": 10, "recorded": False}
    rel = [_RELIABILITY.get(str(o.get("reliability", "")).lower(), "RELIABLE") for o in offers]
    dur = [_DURABILITY.get(str(o.get("durability", "")).lower(), "VOLATILE") for o in offers]
    depth = max(int(o.get("depth", 10) or 10) for o in offers)
    return {"reliable": all(r == "RELIABLE" for r in rel), "transient_local": all(d == "TRANSIENT_LOCAL" for d in dur),
            "depth": depth, "recorded": True}


def read_bag(files: Sequence[Path], wanted: Optional[set]) -> tuple[dict, list]:
    """Channels {topic: (type, qos)} and messages [(log_ns, topic, cdr)] in log-time order."""
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    channels: dict[str, tuple[str, dict]] = {}
    messages: list[tuple[int, int, str, bytes]] = []
    for fi, path in enumerate(files):
        schemas: dict[int, str] = {}
        by_id: dict[int, str] = {}
        with open(path, "rb") as f:
            try:
                for rec in StreamReader(f, validate_crcs=True, record_size_limit=max(1024, path.stat().st_size)).records:
                    if isinstance(rec, Schema):
                        schemas[rec.id] = rec.name
                    elif isinstance(rec, Channel):
                        by_id[rec.id] = rec.topic
                        if rec.topic not in channels:
                            channels[rec.topic] = (schemas.get(rec.schema_id, ""),
                                                   recorded_qos(rec.metadata.get("offered_qos_profiles", "")))
                    elif isinstance(rec, Message):
                        topic = by_id.get(rec.channel_id)
                        if topic is not None and (wanted is None or topic in wanted):
                            messages.append((rec.log_time, fi, topic, bytes(rec.data)))
            except Exception as exc:  # noqa: BLE001 - a damaged bag: play what was intact
                print(f"[sm-play] {path}: damaged after {len(messages)} message(s): {exc}", file=sys.stderr)
    messages.sort(key=lambda m: (m[0], m[1]))   # log time; stable within a file
    if wanted is not None:
        channels = {t: c for t, c in channels.items() if t in wanted}
    return channels, [(t, topic, data) for t, _, topic, data in messages]


def play(bag: str, topics: Optional[Sequence[str]] = None, rate: float = 1.0, loop: bool = False,
         wait: float = 10.0, quiet: bool = False, allow_commands: bool = False, clock: bool = False) -> dict[str, int]:
    """Publish the bag's messages; returns the count published per topic."""
    if rate < 0:
        raise ValueError(f"rate={rate}: must be 0 (as fast as subscribers take it) or positive")
    ros_env.configure(os.environ)
    import rclpy
    from rclpy.duration import Duration
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    from .bag import message_class

    files = bag_files(Path(bag))
    wanted = {("/" + t.lstrip("/")) for t in topics} if topics else None
    channels, messages = read_bag(files, wanted)
    if wanted:
        missing = sorted(wanted - set(channels))
        if missing:
            raise ValueError(f"--topics: {missing} not in {bag} (it has {sorted(channels)})")
    commands = sorted(t for t, (type_name, _) in channels.items() if type_name in COMMAND_TYPES)
    if commands and not allow_commands:
        raise ValueError(f"{bag} holds command topics {commands} ({', '.join(sorted({channels[t][0] for t in commands}))}"
                         f"): playing them would drive a live arm; leave them out with --topics, or pass "
                         f"--allow-commands when no arm listens")
    say = (lambda text: None) if quiet else (lambda text: print(f"[sm-play] {text}", flush=True))
    from rclpy.signals import SignalHandlerOptions

    stop = {"now": False}
    rclpy.init(args=["sm_play"], signal_handler_options=SignalHandlerOptions.NO)  # Ctrl-C: stop cleanly
    previous = {s: signal.signal(s, lambda *_: stop.update(now=True)) for s in (signal.SIGINT, signal.SIGTERM)}
    node = rclpy.create_node("sm_play")
    counts = {t: 0 for t in channels}
    try:
        pubs = {}
        for topic, (type_name, q) in channels.items():
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=max(q["depth"], 1000 if rate == 0 else 10),
                             reliability=ReliabilityPolicy.RELIABLE if q["reliable"] else ReliabilityPolicy.BEST_EFFORT,
                             durability=(DurabilityPolicy.TRANSIENT_LOCAL if q["transient_local"]
                                         else DurabilityPolicy.VOLATILE))
            pubs[topic] = (node.create_publisher(message_class(type_name), topic, qos), q["reliable"])
        clock_pub = None
        if clock:
            from rosgraph_msgs.msg import Clock
            clock_pub = node.create_publisher(Clock, "/clock", QoSProfile(
                history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE))
            clock_msg = Clock()
        last_clock = None
        deadline = time.monotonic() + wait
        while time.monotonic() < deadline and not stop["now"]:
            if all(p.get_subscription_count() > 0 for p, _ in pubs.values()) and (
                    clock_pub is None or clock_pub.get_subscription_count() > 0):
                break
            rclpy.spin_once(node, timeout_sec=0.05)
        unmatched = sorted(t for t, (p, _) in pubs.items() if p.get_subscription_count() == 0)
        if unmatched:
            say(f"no subscriber after {wait:g}s on {unmatched}; playing anyway")
        say(f"playing {len(messages)} message(s) on {len(pubs)} topic(s) from {bag} at "
            f"{'as fast as subscribers take it' if rate == 0 else f'rate {rate:g}'}{' in a loop' if loop else ''}")
        # rate 0: how many messages may be in flight per topic before waiting for acknowledgements
        window = {}
        for topic, (pub, reliable) in pubs.items():
            depths = [i.qos_profile.depth for i in node.get_subscriptions_info_by_topic(topic)
                      if i.qos_profile.history == HistoryPolicy.KEEP_LAST]
            window[topic] = max(1, min(depths) // 2) if depths else 50
        unacked = {t: 0 for t in pubs}
        while not stop["now"]:
            t0_wall = time.monotonic()
            t0_log = messages[0][0] if messages else 0
            for log_ns, topic, data in messages:
                if stop["now"]:
                    break
                if rate > 0:
                    delay = t0_wall + (log_ns - t0_log) * 1e-9 / rate - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                if clock_pub is not None and (last_clock is None or log_ns >= last_clock + 10_000_000
                                              or log_ns < last_clock):
                    clock_msg.clock.sec, clock_msg.clock.nanosec = divmod(log_ns, 1_000_000_000)
                    clock_pub.publish(clock_msg)
                    last_clock = log_ns
                pub, reliable = pubs[topic]
                pub.publish(data)
                counts[topic] += 1
                if rate == 0 and reliable:
                    unacked[topic] += 1
                    if unacked[topic] >= window[topic]:
                        while not pub.wait_for_all_acked(Duration(seconds=0.5)) and not stop["now"]:
                            pass
                        unacked[topic] = 0
            if not loop:
                break
        # let late acknowledgements and latched deliveries go out before the publishers vanish
        for pub, reliable in pubs.values():
            if reliable and not stop["now"]:
                pub.wait_for_all_acked(Duration(seconds=2.0))
        say("published " + ", ".join(f"{t}: {n}" for t, n in counts.items()))
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return counts


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(prog="sm-play", description=__doc__.split("\n\n")[0])
    ap.add_argument("bag", metavar="BAG", help="an .mcap file or a rosbag2 folder (metadata.yaml + *.mcap)")
    ap.add_argument("--topics", nargs="+", metavar="TOPIC", help="play only these topics")
    ap.add_argument("--rate", type=float, default=1.0,
                    help="times real time (default 1); 0 = as fast as subscribers take it, losing nothing")
    ap.add_argument("--loop", action="store_true", help="play again until Ctrl-C")
    ap.add_argument("--wait", type=float, default=10.0, help="seconds to wait for subscribers before playing")
    ap.add_argument("--quiet", action="store_true")
    ap.add_argument("--clock", action="store_true", help="also publish /clock from the bag's log times "
                    "(for nodes with use_sim_time:=true)")
    ap.add_argument("--allow-commands", action="store_true",
                    help="also play command topics (JointTrajectory, Float64MultiArray): only when no arm listens")
    args = ap.parse_args(argv)
    try:
        play(args.bag, args.topics, args.rate, args.loop, args.wait, args.quiet, args.allow_commands, args.clock)
    except (FileNotFoundError, ValueError) as exc:
        print(f"sm-play: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
