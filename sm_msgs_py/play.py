"""sm-play BAG: republish a bag's topics onto the graph, the way ``ros2 bag play`` does.

``sm-play BAG [--topics T ...] [--rate R] [--loop]``. BAG is one .mcap file or a rosbag2 folder
(metadata.yaml and *.mcap, its files merged in log-time order). The bag is streamed, never loaded:
memory stays bounded by a short per-file reorder window whatever the bag's size. Each topic is published with the QoS the bag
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
import heapq
import os
import sys
import time
import warnings
from pathlib import Path
from typing import Any, Iterator, Optional, Sequence

import yaml

from . import ros_env, signals
from .bag import BagDamagedWarning, bag_files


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


# a file's messages are played in log-time order through a reorder window this long (log time)
# and this big: our recorder writes each message as its callback runs (wall clock, one thread), so
# its files are in log-time order unless the clock steps back; another writer's may be nearly so
REORDER_NS = 500_000_000
REORDER_BYTES = 16 << 20


def bag_channels(files: Sequence[Path], wanted: Optional[set]) -> tuple[dict, Optional[int]]:
    """Channels {topic: (type, qos)} of the bag's files (the first file naming a topic wins) and
    how many messages they hold on the played topics (None when a file has no statistics). From
    each file's summary; a file without one is scanned for its channel records (nothing kept)."""
    from mcap.reader import make_reader

    from .bag import BagReader

    channels: dict[str, tuple[str, dict]] = {}
    total: Optional[int] = 0
    for path in files:
        summary = None
        try:
            with open(path, "rb") as f:
                summary = make_reader(f).get_summary()
        except Exception:  # noqa: BLE001 - no usable summary: scan instead
            summary = None
        if summary is not None:
            schemas, chans = summary.schemas, summary.channels
        else:
            schemas, chans = BagReader(path).schemas_and_channels()
        for ch in chans.values():
            if ch.topic not in channels:
                schema = schemas.get(ch.schema_id)
                channels[ch.topic] = (schema.name if schema is not None else "",
                                      recorded_qos(ch.metadata.get("offered_qos_profiles", "")))
        if summary is None or summary.statistics is None:
            total = None
        elif total is not None:
            counts = summary.statistics.channel_message_counts
            total += sum(counts.get(cid, 0) for cid, ch in chans.items() if wanted is None or ch.topic in wanted)
    if wanted is not None:
        channels = {t: c for t, c in channels.items() if t in wanted}
    return channels, total


def file_messages(path: Path, wanted: Optional[set], late: dict) -> Iterator[tuple[int, str, bytes]]:
    """One file's messages (log_ns, topic, cdr), streamed by :class:`BagReader` in log-time order
    within the reorder window (REORDER_NS of log time, at most REORDER_BYTES held). A message older
    than one already played (out of order by more than the window) is played as read and counted in
    ``late[path]``. A damaged file plays what was intact and says so."""
    from .bag import BagReader

    reader = BagReader(path)
    heap: list = []
    held = seq = read = 0
    newest = last = None

    def out():
        nonlocal held, last
        t, _, topic, data = heapq.heappop(heap)
        held -= len(data)
        if last is not None and t < last:
            late[path] = late.get(path, 0) + 1
        last = t if last is None else max(last, t)
        return t, topic, data

    for m in reader.messages(topics=wanted, decode=False):
        data = m.message if isinstance(m.message, bytes) else bytes(m.message)
        read += 1
        newest = m.log_time_ns if newest is None else max(newest, m.log_time_ns)
        heapq.heappush(heap, (m.log_time_ns, seq, m.topic, data))   # seq: equal times keep file order
        seq += 1
        held += len(data)
        while heap and (heap[0][0] < newest - REORDER_NS or held > REORDER_BYTES):
            yield out()
    while heap:
        yield out()
    if reader.damaged:
        print(f"[sm-play] {path}: damaged after {read} message(s): {reader.error}", file=sys.stderr)


def bag_messages(files: Sequence[Path], wanted: Optional[set], late: Optional[dict] = None
                 ) -> Iterator[tuple[int, str, bytes]]:
    """The messages (log_ns, topic, cdr) of all the bag's files merged in log-time order (equal
    times: the earlier file first), streamed: memory is bounded by the reorder windows, not the bag."""
    late = {} if late is None else late
    return heapq.merge(*(file_messages(p, wanted, late) for p in files), key=lambda m: m[0])


OWN_NODES = {"sm_play", "sm_recorder", "sm_robot", "sm_launch", "sm_foxglove"}   # this project's readers


def foreign_command_readers(node, topic: str) -> list[str]:
    """The nodes outside this project subscribed to a command topic (a controller: it would move)."""
    return sorted({f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in node.get_subscriptions_info_by_topic(topic)
                   if i.node_name not in OWN_NODES})


def play(bag: str, topics: Optional[Sequence[str]] = None, rate: float = 1.0, loop: bool = False,
         wait: float = 10.0, quiet: bool = False, allow_commands: bool = False, clock: bool = False,
         force: bool = False) -> dict[str, int]:
    """Publish the bag's messages; returns the count published per topic. Command topics only with
    ``allow_commands``, and even then not while a node outside this project (a controller) reads
    one, unless ``force``: checked before playing and every half second while playing."""
    if rate < 0:
        raise ValueError(f"rate={rate}: must be 0 (as fast as subscribers take it) or positive")
    files = bag_files(Path(bag))
    wanted = {("/" + t.lstrip("/")) for t in topics} if topics else None
    channels, total = bag_channels(files, wanted)
    commands = _refuse_commands(bag, channels, wanted, allow_commands)
    say = (lambda text: None) if quiet else (lambda text: print(f"[sm-play] {text}", flush=True))
    ros_env.configure(os.environ)
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    stop = signals.install()  # Ctrl-C: a request the loops below check, never an exception in rclpy
    rclpy.init(args=["sm_play"], signal_handler_options=SignalHandlerOptions.NO)
    player = _Player(rclpy.create_node("sm_play"), channels, commands, rate, clock, force, stop)
    try:
        with warnings.catch_warnings():          # a damaged file is reported by file_messages
            warnings.simplefilter("ignore", BagDamagedWarning)
            player.wait_for_subscribers(wait, say)
            say(f"playing {total if total is not None else 'the'} message(s) on {len(player.pubs)} topic(s) from "
                f"{bag} at {'as fast as subscribers take it' if rate == 0 else f'rate {rate:g}'}"
                f"{' in a loop' if loop else ''}")
            late: dict = {}
            while not stop.requested:
                player.play_once(bag_messages(files, wanted, late))
                if not loop:
                    break
            player.drain()
        for path, n in late.items():
            say(f"{path}: {n} message(s) more than {REORDER_NS * 1e-9:g} s (or {REORDER_BYTES >> 20} MB) out of "
                f"log-time order: played as read")
        say("published " + ", ".join(f"{t}: {n}" for t, n in player.counts.items()))
    finally:
        player.node.destroy_node()
        rclpy.try_shutdown()
    return player.counts


def _refuse_commands(bag: str, channels: dict, wanted: Optional[set], allow_commands: bool) -> list[str]:
    """The played command topics; ValueError for a --topics name the bag lacks, or for command
    topics without --allow-commands."""
    if wanted:
        missing = sorted(wanted - set(channels))
        if missing:
            raise ValueError(f"--topics: {missing} not in {bag} (it has {sorted(channels)})")
    commands = sorted(t for t, (type_name, _) in channels.items() if type_name in COMMAND_TYPES)
    if commands and not allow_commands:
        raise ValueError(f"{bag} holds command topics {commands} ({', '.join(sorted({channels[t][0] for t in commands}))}"
                         f"): playing them would drive a live arm; leave them out with --topics, or pass "
                         f"--allow-commands when no arm listens")
    return commands


class _Player:
    """The publishers (each topic with its recorded QoS), the optional /clock, and the pacing."""

    def __init__(self, node, channels: dict, commands: list[str], rate: float, clock: bool, force: bool, stop):
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        from .bag import message_class

        self.node, self.commands, self.rate, self.force, self.stop = node, commands, rate, force, stop
        self.counts = {t: 0 for t in channels}
        self.pubs = {}
        for topic, (type_name, q) in channels.items():
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=max(q["depth"], 1000 if rate == 0 else 10),
                             reliability=ReliabilityPolicy.RELIABLE if q["reliable"] else ReliabilityPolicy.BEST_EFFORT,
                             durability=(DurabilityPolicy.TRANSIENT_LOCAL if q["transient_local"]
                                         else DurabilityPolicy.VOLATILE))
            self.pubs[topic] = (node.create_publisher(message_class(type_name), topic, qos), q["reliable"])
        self.clock_pub = self.clock_msg = None
        if clock:
            from rosgraph_msgs.msg import Clock
            self.clock_pub = node.create_publisher(Clock, "/clock", QoSProfile(
                history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE))
            self.clock_msg = Clock()
        self.window: dict[str, int] = {}
        self.unacked = {t: 0 for t in self.pubs}

    def wait_for_subscribers(self, wait: float, say) -> None:
        """Until every played topic has a subscriber (at most ``wait`` s); then the command check
        and, for --rate 0, how many messages may be in flight per topic."""
        import rclpy
        from rclpy.qos import HistoryPolicy

        deadline = time.monotonic() + wait
        while time.monotonic() < deadline and not self.stop.requested:
            if all(p.get_subscription_count() > 0 for p, _ in self.pubs.values()) and (
                    self.clock_pub is None or self.clock_pub.get_subscription_count() > 0):
                break
            rclpy.spin_once(self.node, timeout_sec=0.05)
        self.check_commands()
        unmatched = sorted(t for t, (p, _) in self.pubs.items() if p.get_subscription_count() == 0)
        if unmatched:
            say(f"no subscriber after {wait:g}s on {unmatched}; playing anyway")
        for topic in self.pubs:
            depths = [i.qos_profile.depth for i in self.node.get_subscriptions_info_by_topic(topic)
                      if i.qos_profile.history == HistoryPolicy.KEEP_LAST]
            self.window[topic] = max(1, min(depths) // 2) if depths else 50

    def check_commands(self) -> None:
        for topic in self.commands:
            readers = foreign_command_readers(self.node, topic)
            if readers and not self.force:
                raise ValueError(f"{readers} subscribe to the command topic {topic}: playing would move a live arm; "
                                 f"stop its controller first (or pass --force if it is a stand-in you mean to drive)")

    def play_once(self, messages: Iterator[tuple[int, str, bytes]]) -> None:
        """One pass over the bag, paced by log time (``rate``), the clock starting from the bag's start."""
        t0_wall, t0_log, last_clock = time.monotonic(), None, None
        next_check = time.monotonic() + 0.5
        for log_ns, topic, data in messages:
            if self.stop.requested:
                break
            t0_log = log_ns if t0_log is None else t0_log
            if self.rate > 0:
                delay = t0_wall + (log_ns - t0_log) * 1e-9 / self.rate - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            if self.clock_pub is not None and (last_clock is None or log_ns >= last_clock + 10_000_000):
                self.clock_msg.clock.sec, self.clock_msg.clock.nanosec = divmod(log_ns, 1_000_000_000)
                self.clock_pub.publish(self.clock_msg)
                last_clock = log_ns
            if self.commands and time.monotonic() >= next_check:
                self.check_commands()          # a controller that appeared meanwhile stops the play
                next_check = time.monotonic() + 0.5
            self.publish(topic, data)

    def publish(self, topic: str, data: bytes) -> None:
        """--rate 0 on a reliable topic: never more unacknowledged than the subscribers' window."""
        from rclpy.duration import Duration

        pub, reliable = self.pubs[topic]
        pub.publish(data)
        self.counts[topic] += 1
        if self.rate == 0 and reliable:
            self.unacked[topic] += 1
            if self.unacked[topic] >= self.window[topic]:
                while not pub.wait_for_all_acked(Duration(seconds=0.5)) and not self.stop.requested:
                    pass
                self.unacked[topic] = 0

    def drain(self) -> None:
        """Let late acknowledgements and latched deliveries go out before the publishers vanish."""
        from rclpy.duration import Duration

        for pub, reliable in self.pubs.values():
            if reliable and not self.stop.requested:
                pub.wait_for_all_acked(Duration(seconds=2.0))


def main(argv: Optional[Sequence[str]] = None) -> int:
    signals.install()  # first: a Ctrl-C while the bag is opened is a request too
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
    ap.add_argument("--force", action="store_true",
                    help="with --allow-commands: play them even while a node outside this project (a controller) "
                         "subscribes to them")
    args = ap.parse_args(argv)
    try:
        play(args.bag, args.topics, args.rate, args.loop, args.wait, args.quiet, args.allow_commands, args.clock,
             force=args.force)
    except (FileNotFoundError, ValueError) as exc:
        print(f"sm-play: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
