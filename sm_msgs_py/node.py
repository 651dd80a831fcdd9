"""What every node of the graph shares: start-up, clean shutdown, parameters, rejections.

Nodes are thin shells; this keeps their shells short and alike:
``run(MyNode)`` configures the ROS environment, spins until SIGINT/SIGTERM or until the node
asks to finish, and shuts down cleanly: its own signal handlers only stop the spin, so
``close()`` still runs with a live context (a last partial batch is published, not lost), the
final counters are published and acknowledged, and the process exits 0. :class:`Rejections`
counts malformed input and logs a throttled warning naming the field and value, so a node keeps
serving good messages; ``guarded`` callbacks also catch any other exception (counted as
``unexpected``, logged with its traceback) and account DDS sequence numbers (gaps, messages
missed before the first one). :class:`Latched` keeps the first consistent once-published input.

Parameters the ROS way (:meth:`SmNode.param`): typed from the default, described, ranged
(``integer_range`` / ``floating_point_range``, shown by ``ros2 param describe``), read-only unless
the node can act on a change; an integer given for a float parameter is taken as a float; an
impossible value (wrong type, out of range, not one of the choices) stops the node at start with a
:class:`ParameterError` that names the node, the parameter and the value.

Executors: each node spins one :class:`SingleThreadedExecutor` (its callbacks share state and
need no parallelism); a node with its own worker thread (the learner) guards what both touch
with a lock. A node class can ask for a :class:`MultiThreadedExecutor` with ``executor_threads``,
and must then put its callbacks in explicit callback groups.
"""
from __future__ import annotations

import math
import os
import sys
import threading
import time
import traceback
from collections import Counter
from dataclasses import dataclass
from typing import Any, Callable, Sequence

from . import ros_env, signals

ros_env.configure(os.environ)

import rclpy  # noqa: E402
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,  # noqa: E402
                                SetParametersResult)
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException  # noqa: E402
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor, SingleThreadedExecutor  # noqa: E402
from rclpy.duration import Duration  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.publisher import Publisher  # noqa: E402
from rclpy.qos import ReliabilityPolicy  # noqa: E402
from rclpy.signals import SignalHandlerOptions  # noqa: E402

from . import codecs, graph, topics  # noqa: E402
from .errors import ContractError  # noqa: E402
from .publishers import CountingPublisher, HeldPublisher  # noqa: E402
from .reliability import SequenceTracker, topic_key  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402


# what rmw reports for a node until its participant's discovery info (its node names) arrives
UNKNOWN_NODE_NAME = "_NODE_NAME_UNKNOWN_"
MAX_DRAIN_S = 10.0    # the longest a node keeps spinning after a stop because it is still draining()

class ParameterError(ValueError):
    """A node parameter with an impossible value; the message names node, parameter and value."""

    def __init__(self, node: str, name: str, value: Any, reason: str) -> None:
        self.node, self.name, self.value, self.reason = node, name, value, reason
        super().__init__(f"{node}: parameter {name}={value!r}: {reason}")


_INT_MAX = 2**63 - 1
_TYPE_NAMES = {bool: "bool", int: "integer", float: "double", str: "string", list: "array"}


def _type_name(value: Any) -> str:
    return _TYPE_NAMES.get(type(value), type(value).__name__)


@dataclass(frozen=True)
class ParamSpec:
    """What :meth:`SmNode.param` checks a value against (at start and on a later set)."""

    name: str
    default: Any
    low: float | None = None
    high: float | None = None
    choices: tuple | None = None

    def check(self, value: Any) -> str | None:
        """Why ``value`` is impossible, or None."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            if self.choices is not None and value not in self.choices:
                return f"must be one of {', '.join(map(repr, self.choices))}"
            return None
        if isinstance(value, float) and not math.isfinite(value):
            return "must be a finite number"
        if self.low is not None and value < self.low:
            return f"must be >= {self.low}" + (f" and <= {self.high}" if self.high is not None else "")
        if self.high is not None and value > self.high:
            return f"must be <= {self.high}" + (f" and >= {self.low}" if self.low is not None else "")
        if self.choices is not None and value not in self.choices:
            return f"must be one of {', '.join(map(repr, self.choices))}"
        return None

    def bounds_text(self) -> str:
        if self.choices is not None:
            return "one of " + ", ".join(map(str, self.choices))
        if self.low is None and self.high is None:
            return ""
        lo = "-inf" if self.low is None else str(self.low)
        hi = "inf" if self.high is None else str(self.high)
        return f"range [{lo}, {hi}]"


class Rejections:
    """Counts rejected messages per topic; warns at most once per ``period`` seconds."""

    def __init__(self, node: Node, period: float = 2.0) -> None:
        self.node = node
        self.period = period
        self.counts: Counter[str] = Counter()
        self._last = 0.0
        self._last_unexpected = 0.0
        self.unexpected_count = 0
        self._lock = threading.Lock()

    def _resolve(self, topic: str) -> str:
        if not topic.startswith("/"):
            try:
                return self.node.resolve_topic_name(topic)
            except Exception:  # noqa: BLE001 - a name rcl cannot resolve is still worth counting
                pass
        return topic

    def reject(self, topic: str, error: Exception, always: bool = False) -> None:
        """Count a rejected message on ``topic`` (relative names are resolved: the counters and the
        warning name the topic as it is on the graph, namespace included); warn throttled, or
        ``always`` for rare events that matter (a conflicting latched input)."""
        topic = self._resolve(topic)
        with self._lock:
            self.counts[topic] += 1
            now = time.monotonic()
            if always or now - self._last >= self.period:
                self._last = now
                self.node.get_logger().warning(
                    f"rejected a message on {topic} ({self.counts[topic]} so far): {error}")

    def unexpected(self, topic: str, error: BaseException) -> None:
        """Last resort: an exception no decoder foresaw. Counted like a rejection (and apart as
        ``unexpected``), logged with its traceback at most once per period; the node goes on."""
        topic = self._resolve(topic)
        with self._lock:
            self.counts[topic] += 1
            self.unexpected_count += 1
            now = time.monotonic()
            log = now - self._last_unexpected >= self.period
            if log:
                self._last_unexpected = now
        if log:
            tb = "".join(traceback.format_exception(type(error), error, error.__traceback__, limit=4))
            self.node.get_logger().error(
                f"unexpected {type(error).__name__} handling a message on {topic} "
                f"({self.unexpected_count} so far); message dropped, node goes on:\n{tb}")

    @property
    def total(self) -> int:
        with self._lock:
            return sum(self.counts.values())

    def snapshot(self) -> dict[str, int]:
        """A copy of the counts (another thread may be rejecting meanwhile)."""
        with self._lock:
            return dict(self.counts)


_UNCOUNTED = ("/parameter_events", "/rosout")


class Latched:
    """A once-published input (world description, probe grid, probe positions): the first
    consistent message wins. An identical repeat (a restarted publisher) is accepted silently; a
    different one is rejected, counted (``conflicts``) and warned about with the topic's
    publishers, and the accepted value stays. A genuine change of world is a new run."""

    def __init__(self, node: "SmNode", topic: str, equal: Callable[[Any, Any], bool] | None = None) -> None:
        self.node = node
        self.topic = topic
        self.value: Any = None
        self.conflicts = 0
        self._equal = equal or (lambda a, b: a == b)
        node.latched_inputs.append(self)

    def offer(self, value: Any) -> bool:
        """True when ``value`` became (or already is) the accepted one; False (counted, warned)
        when it conflicts."""
        if self.value is None:
            self.value = value
            return True
        if self._equal(self.value, value):
            return True
        self.conflicts += 1
        self.node.rejections.reject(self.topic, ContractError(
            self.topic, "a different message", "conflicts with the one accepted first; kept the first "
            f"(publishers now: {self.node.publishers_of(self.topic)}). A new world is a new run"), always=True)
        return False


class SmNode(Node):
    """A project node: typed, ranged parameters with descriptions, rejection counter, diagnostics."""

    executor_threads = 1  # > 1: spin a MultiThreadedExecutor (explicit callback groups needed)
    help_only: list | None = None  # --help: param() records (spec, description) here and declares nothing
    help_builds = True  # False: a node whose construction has effects (opens files): --help prints its purpose only
    drain_s = 0.0  # after a stop signal, keep spinning this long (the recorder takes what already arrived)

    def __init__(self, name: str, diagnostics_period: float = 1.0) -> None:
        self._counted: list[CountingPublisher] = getattr(self, "_counted", [])
        super().__init__(name)
        self.rejections = Rejections(self)
        self.sequences = SequenceTracker()
        self.last_info: dict = {}  # the message info of the message a guarded handler is given
        self.latched_inputs: list[Latched] = []
        self._param_specs: dict[str, ParamSpec] = {}
        self._param_handlers: dict[str, Callable[[Any], None]] = {}
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)
        self.finished = threading.Event()
        self.exit_code = 0
        self.fatal_reason = ""  # why the node stopped the run (fail()): sent whole in its final counters
        self.extra_nodes: list[Node] = []   # nodes of this process spun with it (a stand-in arm's controller)
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS.name, topics.DIAGNOSTICS.qos)
        if diagnostics_period > 0:
            self.create_timer(diagnostics_period, self.publish_diagnostics)

    def param(self, name: str, default: Any, description: str, *, low: float | None = None,
              high: float | None = None, choices: Sequence[Any] | None = None,
              on_change: Callable[[Any], None] | None = None) -> Any:
        """Declare a typed parameter (the type of ``default``) and return its value.

        ``low``/``high`` (inclusive) become the descriptor's integer or floating-point range,
        ``choices`` is listed in its constraints; the parameter is read-only unless the node acts
        on a change (``on_change`` is then called with the new, validated value). An integer given
        for a float parameter is taken as that float. Raises :class:`ParameterError` (naming
        node, parameter and value) for a wrong type or an impossible value.
        """
        spec = ParamSpec(name, default, low, high, tuple(choices) if choices is not None else None)
        if SmNode.help_only is not None:
            SmNode.help_only.append((spec, description))
            return default
        descriptor = ParameterDescriptor(description=description, read_only=on_change is None)
        if isinstance(default, float) and (low is not None or high is not None):
            descriptor.floating_point_range = [FloatingPointRange(
                from_value=float(-sys.float_info.max if low is None else low),
                to_value=float(sys.float_info.max if high is None else high), step=0.0)]
        elif isinstance(default, int) and not isinstance(default, bool) and (low is not None or high is not None):
            descriptor.integer_range = [IntegerRange(from_value=int(-_INT_MAX - 1 if low is None else low),
                                                     to_value=int(_INT_MAX if high is None else high), step=1)]
        if spec.bounds_text():
            descriptor.additional_constraints = spec.bounds_text()
        given = self._coerce_override(name, default)
        if given is not None:
            reason = spec.check(given)
            if reason:
                raise ParameterError(self.get_name(), name, given, reason)
        try:
            value = self.declare_parameter(name, default, descriptor).value
        except InvalidParameterTypeException as exc:
            raise ParameterError(self.get_name(), name, given,
                                 f"expected a {_type_name(default)} (default {default!r})") from exc
        except InvalidParameterValueException as exc:
            raise ParameterError(self.get_name(), name, given, str(exc)) from exc
        reason = spec.check(value)
        if reason:  # an impossible default is a bug in the node; say so the same way
            raise ParameterError(self.get_name(), name, value, reason)
        self._param_specs[name] = spec
        if on_change is not None:
            self._param_handlers[name] = on_change
        return value

    def _coerce_override(self, name: str, default: Any) -> Any:
        """The value given for ``name`` (params file or -p), an integer for a float made a float
        in place so rclpy accepts it; None when nothing was given."""
        overrides = getattr(self, "_parameter_overrides", None)
        if not isinstance(overrides, dict) or name not in overrides:
            return None
        given = overrides[name].value
        if isinstance(default, float) and isinstance(given, int) and not isinstance(given, bool):
            overrides[name] = Parameter(name, Parameter.Type.DOUBLE, float(given))
            return float(given)
        if isinstance(default, list) and isinstance(given, (list, tuple)) and not given:
            return list(given)
        return given

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """A later ``ros2 param set``: validate against the declared spec (read-only is rclpy's)."""
        for p in params:
            spec = self._param_specs.get(p.name)
            if spec is not None:
                reason = spec.check(p.value)
                if reason:
                    return SetParametersResult(successful=False, reason=f"{p.name}={p.value!r}: {reason}")
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, params: list[Parameter]) -> None:
        for p in params:
            handler = self._param_handlers.get(p.name)
            if handler is not None:
                handler(p.value)

    def create_publisher(self, msg_type: Any, topic: str, qos_profile: Any, **kwargs: Any) -> Publisher:
        """Every publisher of a project node counts its messages (``published.<topic>``); a
        reliable depth-1 one (the latest-value and latched topics) holds a value back while a
        reader has not acknowledged the previous one (:class:`HeldPublisher`)."""
        latest = (getattr(qos_profile, "depth", 0) == 1
                  and getattr(qos_profile, "reliability", None) == ReliabilityPolicy.RELIABLE)
        kwargs.setdefault("publisher_class", HeldPublisher if latest else CountingPublisher)
        pub = super().create_publisher(msg_type, topic, qos_profile, **kwargs)
        if isinstance(pub, CountingPublisher) and not pub.topic_name.startswith(_UNCOUNTED):
            if not hasattr(self, "_counted"):
                self._counted = []
            self._counted.append(pub)
        if isinstance(pub, HeldPublisher):
            if getattr(self, "_flush_timer", None) is None:   # made here (the node's own thread), idle
                self._flush_timer = self.create_timer(0.01, self.flush_held)
                self._flush_timer.cancel()
            pub.on_hold = self._start_flushing
        return pub

    def _start_flushing(self) -> None:
        """A value waits for an acknowledgement: flush every 10 ms until nothing waits (any thread)."""
        if self._flush_timer.is_canceled():
            self._flush_timer.reset()

    def flush_held(self) -> int:
        """Write what the held publishers can; returns how many values still wait."""
        waiting = sum(p.flush() for p in getattr(self, "_counted", []) if isinstance(p, HeldPublisher))
        timer = getattr(self, "_flush_timer", None)
        if not waiting and timer is not None:
            timer.cancel()
        return waiting

    def counters(self) -> dict[str, float]:
        """Node-specific counters; subclasses extend."""
        return {}

    def waiting_for(self) -> str:
        """What the node waits for now ('' when it is making progress); the launcher names it on a stall."""
        return ""

    def publishers_of(self, topic: str) -> str:
        """The publishers of ``topic`` on the graph, as 'namespace/node (gid ...)' (rclpy's message
        info carries no publisher gid, so a warning names them all)."""
        try:
            infos = self.get_publishers_info_by_topic(self.resolve_topic_name(topic))
        except Exception:  # noqa: BLE001 - a graph query failure only costs the names
            return "unknown"
        names = []
        for info in infos:
            gid = bytes(info.endpoint_gid).hex()[:24]
            if info.node_name == UNKNOWN_NODE_NAME:   # its endpoint is discovered before its node's name
                names.append(f"a node whose name is not discovered yet (gid {gid})")
                continue
            ns = info.node_namespace.rstrip("/")
            names.append(f"{ns}/{info.node_name} (gid {gid})")
        return ", ".join(names) or "none"

    def reliability_counters(self) -> dict[str, float]:
        """Published and matched per publisher, gaps and late matches per subscription."""
        values: dict[str, float] = {"unexpected": self.rejections.unexpected_count,
                                    "gaps": sum(self.sequences.gaps.values()),
                                    "conflicts": sum(x.conflicts for x in self.latched_inputs)}
        for pub in self._counted:
            values[topic_key("published", pub.topic_name)] = pub.published
            values[topic_key("matched", pub.topic_name)] = pub.get_subscription_count()
            if isinstance(pub, HeldPublisher) and (pub.held or pub.superseded):
                values[topic_key("held", pub.topic_name)] = len(pub.held)
                values[topic_key("superseded", pub.topic_name)] = pub.superseded
        for topic, n in list(self.sequences.gaps.items()):
            values[topic_key("gaps", topic)] = n
        for topic, n in list(self.sequences.missed_before_first.items()):
            values[topic_key("missed_before_first", topic)] = n
        return values

    def publish_diagnostics(self, final: bool = False) -> None:
        counts = self.rejections.snapshot()
        values = {"rejected": sum(counts.values()), **self.counters()}
        for topic, n in counts.items():
            values[f"rejected{topic.replace('/', '.')}"] = n
        values.update(self.reliability_counters())
        values["final"] = int(final)
        # this message itself counts: published./diagnostics is incremented by publish()
        values[topic_key("published", self._diag_pub.topic_name)] = self._diag_pub.published + 1
        # the final message carries the fatal reason whole, or nothing (the launcher shows it and
        # keeps it in summary.json); the periodic ones what the node waits for, short
        message = self.fatal_reason if final else self.waiting_for()[:200]
        self._diag_pub.publish(codecs.encode_metrics(values, self.get_name(), message=message,
                                                     stamp_ns=self.now_ns()))

    def now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def guarded(self, topic: str, handler: Callable[[Any], None]) -> Callable[[Any, Any], None]:
        """Wrap a subscription callback: sequence numbers are accounted; a ContractError rejects
        and counts; any other exception is the last resort (counted, logged); none kills the node."""
        name = topic
        if not topic.startswith("/"):
            try:
                name = self.resolve_topic_name(topic)
            except Exception:  # noqa: BLE001
                pass

        def callback(msg: Any, info: Any) -> None:
            try:
                self.last_info = info if isinstance(info, dict) else {}   # for the handler (one thread)
                seq = info.get("publication_sequence_number") if isinstance(info, dict) else None
                self.sequences.see(name, int(seq) if seq is not None else None)
                handler(msg)
            except ContractError as exc:
                self.rejections.reject(topic, exc)
            except Exception as exc:  # noqa: BLE001 - the last resort: log, count, go on
                self.rejections.unexpected(topic, exc)
        return callback

    def finish(self, code: int = 0) -> None:
        """Ask :func:`run` to shut the node down (e.g. the explorer after its last command)."""
        self.exit_code = code
        self.finished.set()

    def fail(self, reason: str, code: int) -> None:
        """Stop the node because it cannot go on: the reason is logged (FATAL) and sent whole in the
        final counters, so the launcher shows it complete and keeps it in summary.json."""
        self.fatal_reason = reason
        self.get_logger().fatal(reason)
        self.finish(code)

    def draining(self) -> bool:
        """After a stop signal, keep spinning while this is true (at most ``MAX_DRAIN_S``): a stand-in
        arm still moving finishes its move, and follows the hold the explorer sends on its stop,
        as a real arm's controller does; the launcher stopping the stand-in is not a power cut."""
        return False

    def close(self) -> None:
        """Release resources before shutdown (threads, files, a last partial batch); subclasses
        extend. Runs while the context is still valid, so it may publish."""

    def _launcher_hears(self) -> bool:
        """The launcher's reader is among the graph's /diagnostics subscriptions, and this node's
        writer is matched with every one of them (another reader, e.g. the recorder's, may match
        first: a count of one is not the launcher)."""
        infos = self.get_subscriptions_info_by_topic(self._diag_pub.topic_name)
        return (any(i.node_name == graph.LAUNCHER for i in infos)
                and self._diag_pub.get_subscription_count() >= len(infos))

    def _await_diagnostics_reader(self, timeout: float, hurry: Callable[[], bool] = lambda: False) -> None:
        """A node its launcher started (``SM_PARENT_PID``) that stops in its first moments may not
        be matched yet with the launcher's /diagnostics reader, and its final counters were then
        lost (the bridge's summary section once came out empty so; an explorer that reached its
        target within a second lost its command counts). Wait for the launcher, at most
        ``timeout``; discovery runs in the middleware's own threads, nothing needs to spin."""
        if not os.environ.get(ros_env.PARENT_PID_VAR, "").isdigit() or self._launcher_hears():
            return
        self.get_logger().info(f"final counters: waiting up to {timeout:g} s for the launcher's /diagnostics reader")
        deadline = time.monotonic() + timeout
        while not self._launcher_hears() and time.monotonic() < deadline and not hurry():
            time.sleep(0.02)

    def shutdown(self, ack_timeout: float = 3.0, hurry: Callable[[], bool] = lambda: False) -> None:
        """close(), then the final counters (once a launcher's reader can hear them); wait until
        every matched reader acknowledged. ``hurry()`` true (a second stop signal) cuts both waits
        short; close() still runs whole."""
        try:
            self.close()
        finally:
            self._await_diagnostics_reader(ack_timeout, hurry)
            deadline = time.monotonic() + ack_timeout   # values held for a slow reader go out first
            while self.flush_held() and time.monotonic() < deadline and not hurry():
                time.sleep(0.005)
            self.publish_diagnostics(final=True)
            deadline = time.monotonic() + ack_timeout
            for pub in self._counted:
                try:
                    while not hurry() and (left := deadline - time.monotonic()) > 0:
                        if pub.wait_for_all_acked(Duration(seconds=min(left, 0.1))):
                            break
                except Exception:  # noqa: BLE001 - best effort at shutdown
                    pass


def make_executor(node: SmNode):
    """The node's executor: single-threaded unless its class asks for more threads."""
    threads = int(getattr(node, "executor_threads", 1) or 1)
    return SingleThreadedExecutor() if threads <= 1 else MultiThreadedExecutor(num_threads=threads)


def run(node_factory: Callable[[], SmNode], args: Sequence[str] | None = None, threads: int | None = None) -> int:
    """Init rclpy, spin the node until SIGINT/SIGTERM or ``node.finish()``, shut down cleanly.

    A :class:`ParameterError` at start is logged (node, parameter, value) and exits with code 2;
    another refused setting (a ValueError or OSError from the node, e.g. resume without a
    checkpoint) exits 1 with its one-line reason. SIGINT/SIGTERM are a request the spin loop
    checks (:mod:`sm_msgs_py.signals`: no exception is ever raised inside an rclpy call): then
    the executor is shut down, ``close()`` runs with a valid context, the final counters are
    published and acknowledged, and the code is the node's (0 unless it finished with another).
    A second signal cuts the drain and the acknowledgement waits short; a third ends the process
    at once. ``threads`` is ignored (the node's class says what executor it needs).
    """
    stop = signals.install()  # first: a stop sent while this process was importing arrives now
    argv = list(sys.argv if args is None else args)
    user = argv[1:argv.index("--ros-args")] if "--ros-args" in argv else argv[1:]
    if "-h" in user or "--help" in user:
        from .node_help import print_help
        return print_help(node_factory, argv[0])
    ros_env.bind_to_parent()  # before rclpy.init: no DDS thread exists yet
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    executor = None
    code = 0
    try:
        node = node_factory()
        executor = make_executor(node)
        executor.add_node(node)
        for extra in node.extra_nodes:
            executor.add_node(extra)
        while rclpy.ok() and not node.finished.is_set() and not stop.requested:
            executor.spin_once(timeout_sec=0.1)
        now = time.monotonic()
        deadline, cap = now + node.drain_s, now + MAX_DRAIN_S
        while rclpy.ok() and not stop.hurried and (
                time.monotonic() < deadline or (time.monotonic() < cap and node.draining())):
            executor.spin_once(timeout_sec=0.02)
        code = node.exit_code
    except ParameterError as exc:
        rclpy.logging.get_logger(exc.node).fatal(str(exc))
        code = 2
    except (ValueError, OSError) as exc:
        if node is not None:
            raise
        print(f"[{getattr(node_factory, '__name__', 'node')}] cannot start: {exc}", file=sys.stderr, flush=True)
        code = 1
    except ExternalShutdownException:
        code = node.exit_code if node is not None else 0
    finally:
        if executor is not None:
            executor.shutdown(timeout_sec=5.0)  # callbacks still running finish first
        if node is not None:
            try:
                if rclpy.ok():
                    node.shutdown(hurry=lambda: stop.hurried)
                else:
                    node.close()
            finally:
                for extra in node.extra_nodes:
                    extra.destroy_node()
                node.destroy_node()
        rclpy.try_shutdown()
        # The counting handlers stay: a signal during interpreter exit must not raise either.
    return code
