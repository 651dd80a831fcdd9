"""What sm-replay takes from bags: the recorded transitions, world description and probe grid
(or, with a robot config, the transitions paired from a robot's raw topics), every malformed
message skipped and counted, a damaged file's intact prefix used and its damage reported."""
from __future__ import annotations

import logging
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Optional

import numpy as np

from sm_msgs_py import codecs, signals, topics
from sm_msgs_py.bag import BagReader, bag_files
from sm_msgs_py.errors import ContractError

from ..data import TransitionData

log = logging.getLogger("sm_learner.experiment.replay")

READ_TOPICS = (topics.WORLD_DESCRIPTION.name, topics.PROBE_MOTOR.name, topics.PROBE_POSITION.name,
               topics.TRANSITIONS.name)


class ReplayError(ValueError):
    """The bags cannot be replayed (no /sm/transitions, no usable transition, inconsistent sizes)."""


class ReplayWarning(UserWarning):
    """A message was skipped, or the bags disagree about something replay could work around."""


def _warn(text: str) -> None:
    log.warning(text)
    warnings.warn(text, ReplayWarning, stacklevel=3)



@dataclass
class BagContents:
    """What replay takes from the bags."""

    data: TransitionData
    world: Optional[codecs.WorldDescription]
    probe_motor: Optional[np.ndarray]
    probe_position: Optional[np.ndarray]
    sizes_from: str                                   # "world_description" or "first message"
    skipped: list = field(default_factory=list)       # one dict per skipped message
    bags: list = field(default_factory=list)          # one report per bag file

    @property
    def skipped_count(self) -> int:
        return len(self.skipped)

    @property
    def damage(self) -> list:
        return [{"path": b["path"], "error": b["error"], "lost": b["lost"]} for b in self.bags if b["damaged"]]

    @property
    def can_evaluate(self) -> bool:
        return self.probe_motor is not None and self.probe_position is not None


def _deserialize(raw: bytes, type_name: str, topic: "topics.Topic"):
    from sm_msgs_py.bag import deserialize

    if type_name and type_name != topic.type:
        raise ContractError("type", type_name, f"{topic.name} must be {topic.type}")
    return deserialize(raw, topic.type)


class _Scan:
    """One pass over the bag files: the transitions kept raw (decoded once the sizes are known),
    the world description checked across bags, the probe grids' messages, what was skipped."""

    def __init__(self) -> None:
        self.skipped: list[dict] = []
        self.reports: list[dict] = []
        self.raw_transitions: list[tuple[dict, int, int, bytes, str]] = []   # (report, index, log time, cdr, type)
        self.world: Optional[codecs.WorldDescription] = None
        self.world_from: Optional[Path] = None
        self.probe_msgs: dict[str, list] = {"motor": [], "position": []}

    def skip(self, path, topic: str, index: int, log_time: int, exc: ContractError, report=None) -> None:
        self.skipped.append({"bag": str(path), "topic": topic, "index": index, "log_time_ns": log_time,
                             "field": exc.field, "reason": str(exc)})
        if report is not None:
            report["skipped"] += 1
        _warn(f"{path}: {topic} message #{index} (log time {log_time}) skipped: field {exc.field}: {exc}")

    def report_of(self, path) -> dict:
        return next(r for r in self.reports if r["path"] == str(path))

    def read(self, path: Path) -> None:
        reader = BagReader(path)
        in_bag = self._topics_of(path, reader)
        report = {"path": str(path), "transitions_messages": 0, "transitions": 0, "skipped": 0,
                  "world_description": None, "probe": False, "damaged": False, "error": "", "lost": 0}
        self.reports.append(report)
        counters = {t: 0 for t in READ_TOPICS}
        specs = {t.name: t for t in (topics.WORLD_DESCRIPTION, topics.PROBE_MOTOR, topics.PROBE_POSITION)}
        for m in reader.messages(in_bag, decode=False):
            signals.raise_if_requested()     # Ctrl-C while reading: between two messages
            name = in_bag[m.topic]
            index = counters[name]
            counters[name] += 1
            if name == topics.TRANSITIONS.name:
                self.raw_transitions.append((report, index, m.log_time_ns, m.message, m.type_name))
                continue
            try:
                msg = _deserialize(m.message, m.type_name, specs[name])
                if name == topics.WORLD_DESCRIPTION.name:
                    self._take_world(codecs.decode_world_description(msg), path, report)
                else:
                    label = "motor" if name == topics.PROBE_MOTOR.name else "position"
                    self.probe_msgs[label].append((path, index, m.log_time_ns, msg))
            except ContractError as exc:
                self.skip(path, m.topic, index, m.log_time_ns, exc, report)
        report.update(damaged=reader.damaged, error=reader.error, lost=reader.lost,
                      transitions_messages=counters[topics.TRANSITIONS.name])

    @staticmethod
    def _topics_of(path: Path, reader: BagReader) -> dict[str, str]:
        """The bag's (absolute) names of the topics replay reads -> their relative contract name."""
        bag_topics = reader.topics()
        found = topics.find(bag_topics, topics.TRANSITIONS)
        if not found:
            raise ReplayError(f"{path}: bag has no {topics.TRANSITIONS.absolute} topic (under any namespace; "
                              f"topics: {sorted(bag_topics) or 'none readable'})")
        if len(found) > 1:
            raise ReplayError(f"{path}: bag holds the transitions of several namespaces {found}; "
                              "record (or replay) one stack per bag")
        namespace = topics.namespace_of(found[0], topics.TRANSITIONS)
        return {topics.resolve(name, namespace): name for name in READ_TOPICS}

    def _take_world(self, desc: codecs.WorldDescription, path: Path, report: dict) -> None:
        report["world_description"] = desc.to_dict()
        world = self.world
        if world is None:
            self.world, self.world_from = desc, path
        elif (len(desc.joint_names), desc.sensation_size) != (len(world.joint_names), world.sensation_size):
            raise ReplayError(
                f"{path}: world description has {len(desc.joint_names)} motors and sensation size "
                f"{desc.sensation_size}, but {self.world_from} has {len(world.joint_names)} and "
                f"{world.sensation_size}: these bags cannot be replayed together")
        elif desc.to_dict() != world.to_dict():
            _warn(f"{path}: world description differs from {self.world_from}'s "
                  f"({desc.world} seed {desc.seed} vs {world.world} seed {world.seed}); "
                  "training on the union of their transitions")

    def transitions(self, files: list[Path]) -> tuple[TransitionData, str]:
        """The transitions decoded (sizes: the world description's, else the first decodable message's)."""
        motor_dim = sensation_dim = None
        sizes_from = "first message"
        if self.world is not None:
            motor_dim, sensation_dim = len(self.world.joint_names), self.world.sensation_size
            sizes_from = "world_description"
        blocks: list[codecs.Transitions] = []
        for report, index, log_time, raw, type_name in self.raw_transitions:
            try:
                batch = codecs.decode_transitions(_deserialize(raw, type_name, topics.TRANSITIONS),
                                                  motor_dim, sensation_dim)
            except ContractError as exc:
                self.skip(report["path"], topics.TRANSITIONS.absolute, index, log_time, exc, report)
                continue
            if motor_dim is None:
                motor_dim, sensation_dim = batch.m_t.shape[1], batch.s_t.shape[1]
            blocks.append(batch)
            report["transitions"] += len(batch)
        if not blocks:
            raise ReplayError(f"no usable {topics.TRANSITIONS.absolute} message in {', '.join(map(str, files))} "
                              f"({len(self.raw_transitions)} read, {len(self.skipped)} skipped)")
        arrays = (np.concatenate([getattr(b, k) for b in blocks]) for k in ("m_t", "s_t", "m_t1", "s_t1"))
        return TransitionData(*arrays), sizes_from

    def probe_grid(self, motor_dim: int) -> tuple[Optional[np.ndarray], Optional[np.ndarray]]:
        """The probe grid's motor states and positions: the first decodable of each; none unless both fit."""
        got: dict[str, Optional[np.ndarray]] = {}
        for label, cols in (("motor", motor_dim), ("position", None)):
            topic = topics.PROBE_MOTOR.absolute if label == "motor" else topics.PROBE_POSITION.absolute
            got[label] = None
            for path, index, log_time, msg in self.probe_msgs[label]:
                try:
                    arr = codecs.decode_matrix(msg, "probe", label, cols)
                except ContractError as exc:
                    self.skip(path, topic, index, log_time, exc, self.report_of(path))
                    continue
                first = got[label]
                if first is None:
                    got[label] = arr
                    self.report_of(path)["probe"] = True
                elif arr.shape != first.shape or not np.array_equal(arr, first):
                    _warn(f"{path}: {topic} differs from the first one read; using the first")
        probe_m, probe_p = got["motor"], got["position"]
        if (probe_m is None) != (probe_p is None):
            missing = topics.PROBE_POSITION.absolute if probe_p is None else topics.PROBE_MOTOR.absolute
            _warn(f"no usable {missing} in the bags: Q_p / Q_h are not evaluated")
            return None, None
        if probe_m is not None and probe_m.shape[0] != probe_p.shape[0]:
            _warn(f"{topics.PROBE_MOTOR.absolute} has {probe_m.shape[0]} rows but {topics.PROBE_POSITION.absolute} "
                  f"has {probe_p.shape[0]}: Q_p / Q_h are not evaluated")
            return None, None
        return probe_m, probe_p


def load_bags(bag_paths: Iterable) -> BagContents:
    """Read and decode the transitions, world description and probe grid of the bags (a file, or
    a rosbag2 folder: the files its metadata.yaml lists, else its ``*.mcap``)."""
    if isinstance(bag_paths, (str, os.PathLike)):
        bag_paths = [bag_paths]
    files = [f for p in bag_paths for f in bag_files(Path(p))]
    if not files:
        raise ReplayError("no bag given")
    scan = _Scan()
    for path in files:
        scan.read(path)
    data, sizes_from = scan.transitions(files)
    probe_m, probe_p = scan.probe_grid(data.motor_dim)
    return BagContents(data, scan.world, probe_m, probe_p, sizes_from, scan.skipped, scan.reports)


def load_robot_bags(bag_paths, robot_config) -> BagContents:
    """``--robot FILE``: pair the bags' raw robot topics into transitions with the live bridge's core
    (:mod:`sm_sim.ros.robot_bag`), instead of reading recorded ``/sm/transitions``."""
    from sm_sim.ros.robot_bag import RobotBagError, pair_robot_bags
    from sm_sim.robot import load_robot_config

    cfg = load_robot_config(robot_config) if isinstance(robot_config, (str, os.PathLike)) else robot_config
    try:
        r = pair_robot_bags(bag_paths, cfg)
    except RobotBagError as exc:
        raise ReplayError(str(exc)) from None
    for entry in r.skipped[:20]:
        _warn(f"{entry['bag']}: {entry['topic']} message #{entry['index']} skipped: {entry['reason']}")
    if not len(r.m_t):
        raise ReplayError(f"no transition could be paired from {', '.join(map(str, bag_paths))}: "
                          f"pairing counters {r.counters}")
    bags = [{**b, "transitions_messages": 0, "transitions": 0, "skipped": 0, "world_description": None,
             "probe": r.probe_position is not None, "lost": 0} for b in r.bags]
    bags[0]["transitions"] = len(r.m_t)
    bags[0]["pairing"] = r.counters
    return BagContents(TransitionData(r.m_t, r.s_t, r.m_t1, r.s_t1), r.world, r.probe_motor, r.probe_position,
                       "robot config", r.skipped, bags)
