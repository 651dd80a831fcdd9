"""What makes a run trustworthy, for sm-launch: settings refused before anything starts, the
publishers' matches awaited before exploring, stalls named, and the checks of summary.json.

Pure functions over the launcher's config and the counters the nodes publish on /diagnostics
(``published.<topic>``, ``matched.<topic>``, ``gaps.<topic>``, ``missed_before_first.<topic>``,
``final``; see sm_msgs_py/reliability.py); no rclpy here.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Mapping

from sm_msgs_py import graph, topics
from sm_msgs_py.reliability import per_topic

NODE_NAMES = {n.key: n.ros_name for n in graph.NODES}
# Nodes of a run (and the launcher's observer): any other publisher on the run's topics is foreign.
OWN_NODE_NAMES = tuple(NODE_NAMES.values()) + (graph.LAUNCHER,)
# Topics that carry messages before the explorer starts (periodic status): a recorder may miss the
# first few of each publisher; the bag's sm_recorder metadata says exactly how many.
EARLY_TOPICS = (topics.DIAGNOSTICS, topics.SIMULATOR_STATUS)
# The graph's data: recorded from the first message on (the explorer starts after every match), and
# without gaps. Other recorded topics (status, a robot's raw streams) may miss messages published
# before the recorder matched them, as long as the recorder's sequence numbers account for each.
STRICT_TOPICS = (topics.WORLD_DESCRIPTION, topics.PROBE_MOTOR, topics.PROBE_POSITION, topics.MOTOR_COMMAND,
                 topics.MOTOR_COMMAND_BATCH, topics.JOINT_STATES, topics.SENSATION, topics.TRANSITIONS,
                 topics.TRANSLATION, topics.ENCODING, topics.LEARNER_STATUS, topics.METRICS)


def _name(topic: topics.Topic, namespace: str) -> str:
    """A contract topic as the nodes report it and the bag holds it: absolute, in the run's namespace."""
    return topics.resolve(topic.name, namespace)


# ---------------------------------------------------------------------- before anything starts
def refuse_impossible(params: Mapping[str, Mapping[str, Any]], transitions: int, nodes: list[str]) -> None:
    """SystemExit naming the settings when the run could never finish as asked (``params``: each
    node's ROS parameters, ``transitions``: the run's target, ``nodes``: the graph's)."""
    from sm_msgs_py.parameters import default
    learner = {**{k: default("learner", k) for k in ("warmup", "buffer_capacity", "batch_size", "resume", "checkpoint")},
               **params.get("learner", {})}
    problems = []
    transitions = int(transitions or 0)
    warmup = int(learner["warmup"])
    if "learner" in nodes and "explorer" in nodes and 0 < transitions < warmup:
        problems.append(f"--transitions {transitions} is below the learner's warm-up (learner.warmup={warmup}): "
                        "the learner would wait for transitions that never come")
    capacity = int(learner["buffer_capacity"])
    if "learner" in nodes and warmup > capacity:
        problems.append(f"learner.warmup={warmup} exceeds learner.buffer_capacity={capacity}")
    batch = int(learner["batch_size"])
    if "learner" in nodes and batch > warmup:
        problems.append(f"learner.batch_size={batch} exceeds learner.warmup={warmup}")
    if "learner" in nodes and learner.get("resume") in (True, "true", "True", 1):
        ckpt = str(learner.get("checkpoint", ""))
        if not ckpt or not Path(ckpt).is_file():
            problems.append(f"learner.resume=true but learner.checkpoint={ckpt!r} does not exist")
    window = int(params.get("explorer", {}).get("window", default("explorer", "window")))
    if "explorer" in nodes and window < 1:
        problems.append(f"explorer.window={window}: must be at least 1")
    if problems:
        raise SystemExit("sm-launch: refused before starting anything:\n  " + "\n  ".join(problems))


def explorer_readers(present: list[str]) -> int:
    """Readers the explorer's command publisher must match before its first command."""
    return max(1, graph.readers(topics.MOTOR_COMMAND_BATCH, present))


def publisher_readiness(present: list[str], namespace: str = "/") -> dict[tuple[str, str], int]:
    """(node, topic) -> readers that node's publisher must have matched before exploring starts
    (as the node itself reports it: a reader seen on the graph is not yet matched by the writer).
    Which publishers, and who reads them, come from the graph's node table."""
    need: dict[tuple[str, str], int] = {}
    for node in graph.NODES:
        if node.key not in present:
            continue
        for topic in node.ready:
            n = graph.readers(topic, present, launcher=True)
            if n:
                need[(node.ros_name, _name(topic, namespace))] = n
    return need


def unmatched(need: Mapping[tuple[str, str], int], diagnostics: Mapping[str, Mapping[str, float]]) -> dict[str, str]:
    """What is still missing, in words, e.g. {'sm_simulator /sm/transitions': '1/2 readers'}."""
    missing = {}
    for (node, topic), n in need.items():
        have = per_topic(diagnostics.get(node, {}), "matched").get(topic, 0)
        if have < n:
            missing[f"{node} {topic}"] = f"{have}/{n} readers matched"
    return missing


# ---------------------------------------------------------------------- while it runs
PROGRESS_KEYS = {n.ros_name: n.progress for n in graph.NODES if n.progress}
STALL_ORDER = tuple(graph.ros_name(k) for k in graph.STALL_ORDER)


class StallWatch:
    """The run stalls when none of its progress counters moved for ``timeout`` seconds; then it
    names the nodes that say what they wait for (their /diagnostics message)."""

    def __init__(self, timeout: float, now: float, expected: tuple[str, ...] = ()) -> None:
        self.timeout = float(timeout)
        self.expected = expected  # node names that must have reported before the clock runs
        self._signature: tuple = ()
        self._since = now

    def check(self, diagnostics: Mapping[str, Mapping[str, float]], waiting: Mapping[str, str],
              now: float) -> tuple[str, str] | None:
        """(stalled node, message) once stalled, else None."""
        sig = tuple(diagnostics.get(n, {}).get(k) for n, keys in PROGRESS_KEYS.items() for k in keys)
        if any(n not in diagnostics for n in self.expected):
            self._since = now  # still starting up
            return None
        if sig != self._signature or any(str(w).startswith("paused:") for w in waiting.values()):
            # a paused explorer (a real arm that stopped) waits for its operator, however long
            self._signature, self._since = sig, now
            return None
        if self.timeout <= 0 or now - self._since < self.timeout:
            return None
        waits = [(n, waiting[n]) for n in STALL_ORDER if waiting.get(n)]
        waits += [(n, w) for n, w in waiting.items() if w and n not in STALL_ORDER]
        if not waits:
            return "graph", f"no progress for {self.timeout:.0f} s and no node says what it waits for"
        node, what = waits[0]
        others = "; ".join(f"{n} waits for {w}" for n, w in waits[1:])
        return node, (f"no progress for {self.timeout:.0f} s: {node} waits for {what}"
                      + (f" (also: {others})" if others else ""))


# ---------------------------------------------------------------------- summary.json checks
def _check(ok: bool | None, detail: str, **extra: Any) -> dict[str, Any]:
    return {"status": "skipped" if ok is None else ("ok" if ok else "failed"), "detail": detail, **extra}


def _finite(x: Any) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(float(x))


def check_metrics(present: list[str], final: Mapping[str, Any], n_metrics: int) -> dict[str, Any]:
    if not ("learner" in present and "evaluator" in present):
        return _check(None, "no learner and evaluator in this run")
    qp, qh = final.get("Q_p"), final.get("Q_h")
    if n_metrics == 0:
        return _check(False, "the evaluator published no metrics (no encoding was evaluated)")
    if not (_finite(qp) and _finite(qh)):
        return _check(False, f"final metrics not finite: Q_p={qp}, Q_h={qh} (degenerate encoding?)")
    return _check(True, f"Q_p {qp:.4g}, Q_h {qh:.4g} at step {final.get('step')}", evaluations=n_metrics)


def check_transitions(present: list[str], diagnostics: Mapping[str, Mapping[str, float]],
                      namespace: str = "/", remote: tuple[str, ...] = ()) -> dict[str, Any]:
    if not ("simulator" in present and "learner" in present):
        return _check(None, "no simulator and learner in this run")
    sim, learner = diagnostics.get("sm_simulator", {}), diagnostics.get("sm_learner", {})
    collected, published = int(sim.get("valid", -1)), int(sim.get("published", -1))
    received = int(learner.get("received", -1))
    gaps = per_topic(learner, "gaps").get(_name(topics.TRANSITIONS, namespace), 0)
    # a node on another machine keeps running after this side stops: its last counters count
    finals = [n for k, n, d in (("simulator", "sm_simulator", sim), ("learner", "sm_learner", learner))
              if d.get("final") != 1.0 and k not in remote]
    facts = dict(collected=collected, published=published, received_by_learner=received, gaps=gaps)
    problems = []
    if published != collected:
        problems.append(f"the simulator published {published} of {collected} collected transitions")
    if received != published:
        problems.append(f"the learner received {received} of {published} published transitions")
    if gaps:
        problems.append(f"{gaps} /sm/transitions message(s) missing in the learner's sequence numbers")
    if finals:
        problems.append(f"no final counters from {', '.join(finals)} (counts may be stale)")
    if problems:
        return _check(False, "; ".join(problems), **facts)
    return _check(True, f"{received} transitions received = {collected} collected, no gaps", **facts)


def recorder_report(bag_path: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """(bag summary, the recorder's completeness metadata) of a closed bag."""
    from sm_msgs_py.bag import BagReader

    reader = BagReader(bag_path)
    summary = reader.summary()
    meta = reader.metadata().get("sm_recorder", {})
    return summary, {k: json.loads(v) for k, v in meta.items()}


HELD_LIMIT_TEXT = "256 newer values"


def check_bag(present: list[str], bag_path: Path, diagnostics: Mapping[str, Mapping[str, float]],
              namespace: str = "/") -> dict[str, Any]:
    """Every message the graph's nodes published is in the bag, or the bag says it missed it
    before matching (status topics only); no gaps; the bag is indexed (closed cleanly)."""
    if "recorder" not in present:
        return _check(None, "no recorder in this run")
    if not bag_path.exists():
        return _check(False, f"no bag at {bag_path}")
    try:
        summary, report = recorder_report(bag_path)
    except Exception as exc:  # noqa: BLE001 - an unreadable bag is a failed check, not a crash
        return _check(False, f"bag unreadable: {exc}")
    return judge_bag(bag_path, summary, report, diagnostics, namespace)


def judge_bag(bag_path: Path, summary: Mapping[str, Any], report: Mapping[str, Any],
              diagnostics: Mapping[str, Mapping[str, float]], namespace: str = "/") -> dict[str, Any]:
    """The bag check over a bag's summary and the recorder's completeness record (pure)."""
    problems = []
    diag_topic = _name(topics.DIAGNOSTICS, namespace)
    strict = {_name(t, namespace) for t in STRICT_TOPICS}
    if not summary.get("indexed") or summary.get("damaged"):
        problems.append(f"bag not closed cleanly (indexed {summary.get('indexed')}, error {summary.get('error')!r}); "
                        f"run `sm-bag repair {bag_path}`")
    if not report:
        problems.append("the bag has no sm_recorder completeness record (recorder killed?)")
    counts = summary.get("message_counts", {})
    # what the recorder was asked to record (and subscribed, or still waited for)
    wanted = set(report.get("recorded", {})) | set(report.get("pending_topics", [])) if report else set(counts)
    per = report.get("per_topic", {})
    by_pub = report.get("by_publisher", {})
    published: dict[str, int] = {}
    not_recorded: dict[str, int] = {}
    for node, values in diagnostics.items():
        if node == "sm_recorder":
            continue  # its own /diagnostics are published while it records them
        for topic, n in per_topic(values, "published").items():
            if topic == diag_topic:
                got = by_pub.get(f"{topic}|{node}", {})
                short = n - int(got.get("received", 0))
                missed = int(got.get("missed_before_first", 0))
                if short > missed:
                    problems.append(f"{topic} from {node}: {short} of {n} not recorded "
                                    f"({missed} accounted as published before the recorder matched)")
                elif missed:
                    not_recorded[f"{topic}|{node}"] = missed
                continue
            published[topic] = published.get(topic, 0) + n
        # a latest-value writer holds a value while a reader has not acknowledged the previous one
        # (sm_msgs_py.publishers.HeldPublisher): one still held, or superseded, never reached anybody
        for topic, n in per_topic(values, "superseded").items():
            if n:
                problems.append(f"{topic} from {node}: {int(n)} value(s) superseded unsent (a reader did not "
                                f"acknowledge for {HELD_LIMIT_TEXT})")
        for topic, n in per_topic(values, "held").items():
            if n:
                problems.append(f"{topic} from {node}: {int(n)} value(s) still held back unsent when it stopped "
                                "(a reader did not acknowledge)")
    not_asked = sorted(t for t in published if t not in wanted)
    for topic, n in sorted(published.items()):
        if topic not in wanted:
            continue  # not asked for (recorder.topics)
        recorded = int(counts.get(topic, 0))
        missed = int(per.get(topic, {}).get("missed_before_first", 0))
        if recorded >= n:
            continue
        if topic not in strict and recorded + missed >= n:
            not_recorded[topic] = n - recorded
            continue
        problems.append(f"{topic}: {recorded} of {n} published messages recorded")
    gaps = {t: v["gaps"] for t, v in per.items() if v.get("gaps")}
    foreign = foreign_publishers(report.get("publishers", {}), per, published, counts, namespace)
    # A gap on a topic a foreign node also published on is not the run's own loss when every
    # message the run's own nodes published is in the bag (checked above): rclpy names no
    # publisher per sample, and a foreign writer's samples the middleware dropped (undecodable
    # bytes) read as a gap. Gaps on topics only the run's nodes published stay decisive.
    strict_gaps = {t: n for t, n in gaps.items() if t in strict and t not in foreign}
    if strict_gaps:
        problems.append(f"sequence gaps in the recording: {strict_gaps}")
    facts = dict(published={t: n for t, n in published.items() if t in wanted},
                 recorded={t: int(counts.get(t, 0)) for t in published if t in wanted},
                 not_recorded_before_match=not_recorded, gaps=gaps, not_asked=not_asked,
                 foreign_publishers=foreign)
    if problems:
        return _check(False, "; ".join(problems), **facts)
    detail = f"{sum(published.values())} published messages on {len(published)} topics all recorded"
    if not_recorded:
        detail += f"; {sum(not_recorded.values())} early status message(s) published before the recorder matched"
    return _check(True, detail, **facts)


def own_node(node: str, namespace: str = "/") -> bool:
    """A node of this run: one of the graph's node names, in the run's namespace."""
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    return any(node == f"{ns}/{name}" for name in OWN_NODE_NAMES)


def foreign_publishers(publishers: Mapping[str, Mapping[str, str]], per: Mapping[str, Mapping[str, int]],
                       published: Mapping[str, int], counts: Mapping[str, int],
                       namespace: str = "/") -> dict[str, dict[str, Any]]:
    """Per topic a node outside this run published on: its publishers (node, gid), the messages
    the bag holds beyond what the run's own nodes published, and the sequence gaps seen there."""
    out: dict[str, dict[str, Any]] = {}
    for topic, by_gid in publishers.items():
        others = [{"node": node, "gid": gid} for gid, node in sorted(by_gid.items()) if not own_node(node, namespace)]
        if others:
            out[topic] = {"publishers": others,
                          "messages_seen": max(0, int(counts.get(topic, 0)) - int(published.get(topic, 0))),
                          "gaps": int(per.get(topic, {}).get("gaps", 0))}
    return out


def gaps_by_node(diagnostics: Mapping[str, Mapping[str, float]]) -> dict[str, dict[str, int]]:
    """Sequence gaps every node saw, per subscribed topic (summary.json ``sequence_gaps``)."""
    out = {}
    for node, values in diagnostics.items():
        g = {t: n for t, n in per_topic(values, "gaps").items() if n}
        if g:
            out[node] = g
    return out


def run_checks(present: list[str], obs_final: Mapping[str, Any], n_metrics: int, bag_path: Path,
               diagnostics: Mapping[str, Mapping[str, float]], namespace: str = "/",
               remote: tuple[str, ...] = (),
               at_recorder_stop: Mapping[str, Mapping[str, float]] | None = None) -> dict[str, dict[str, Any]]:
    """``at_recorder_stop``: remote nodes' counters when the recorder was asked to stop (what
    they published after it cannot be in the bag); the bag is judged against those."""
    return {"metrics_present": check_metrics(present, obs_final, n_metrics),
            "transitions_complete": check_transitions(present, diagnostics, namespace, remote),
            "bag_complete": check_bag(present, bag_path, {**diagnostics, **(at_recorder_stop or {})}, namespace)}


def failed_checks(checks: Mapping[str, Mapping[str, Any]]) -> list[str]:
    return [name for name, c in checks.items() if c["status"] == "failed"]
