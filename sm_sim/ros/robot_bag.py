"""The bridge's pairing, offline: a robot session's raw topics in a bag, paired into transitions.

``sm-replay --robot FILE BAG`` reads the arm's own streams (command topic, joint states, sensation,
optional ground-truth positions) from a bag that any recorder wrote (rosbag2 MCAP: a folder with
metadata.yaml and *.mcap, or one .mcap), feeds them to the same :class:`sm_sim.robot.Pairer` as the
live bridge (with ``segmentation: stillness`` the command topic is neither needed nor read: a
teleoperation bag with only joint states and a sensor pairs its rests) (a fresh one per bag given: each bag is its own session, so the end of one never
pairs with the start of the next), in log-time order (streamed through a 2 s reorder window, so
memory does not grow with the bag) (log time = arrival time, which drives the timeouts; header stamps
decide settling and pairing), and returns the transitions, the probe set and the accounting.
"""
from __future__ import annotations

import heapq
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Optional

import numpy as np

from sm_msgs_py import codecs, signals
from sm_msgs_py.bag import BagDamagedWarning, BagReader, bag_files
from sm_msgs_py.errors import ContractError

from sm_sim.ros import robot_io
from sm_sim.robot import HeldOut, Pairer, RobotConfig

REORDER_NS = 2_000_000_000   # log-time window within which a bag's messages are put back in order
REORDER_BYTES = 32 * 2**20    # ... and the most payload that window holds (2 s of a 640x480 camera is 55 MB)
DECODE_BLOCK, DECODE_BYTES = 1024, 4 * 2**20   # messages decoded together (joint states and scans at once)


class RobotBagError(ValueError):
    """The bags cannot be paired (a configured topic is missing or has another type)."""


@dataclass
class RobotBagContents:
    m_t: np.ndarray
    s_t: np.ndarray
    m_t1: np.ndarray
    s_t1: np.ndarray
    world: codecs.WorldDescription
    probe_motor: Optional[np.ndarray]
    probe_position: Optional[np.ndarray]
    counters: dict
    skipped: list = field(default_factory=list)
    bags: list = field(default_factory=list)


def _types(cfg: RobotConfig) -> dict[str, str]:
    want = {cfg.joint_state_topic: robot_io.JOINT_STATE_TYPE, cfg.sensation_topic: robot_io.sensation_type_name(cfg)}
    if cfg.segmentation == "command":   # stillness: the rests make the samples, a command topic is not read
        want[cfg.command_topic] = robot_io.COMMAND_TYPE_NAMES[cfg.command_type]
    if cfg.ground_truth:
        want[cfg.ground_truth.topic] = robot_io.POINT_TYPE
    return want


def pair_robot_bags(bag_paths: Iterable, cfg: RobotConfig) -> RobotBagContents:
    """Pair the raw robot topics of the bags (in the order given) with the live bridge's core."""
    sessions = [bag_files(Path(p)) for p in ([bag_paths] if isinstance(bag_paths, (str, Path)) else bag_paths)]
    if not any(sessions):
        raise RobotBagError("no bag given")
    want = _types(cfg)
    pairers: list[Pairer] = []
    held = HeldOut(cfg.ground_truth.held_out) if cfg.ground_truth else None
    rows: list = []
    skipped: list[dict] = []
    reports: list[dict] = []

    def take(pairer: Pairer) -> None:
        pairer.finished.clear()        # the failures are in the counters; a sample's sensation is not kept
        for t in pairer.pop_transitions():
            if held is not None:
                if t.p_t is None or t.p_t1 is None:
                    continue
                if held.take(t):
                    continue
            rows.append(t)

    for files in sessions:
        if pairers:  # a new session: a sample in progress at the end of the last one fails there
            pairers[-1].end()
            take(pairers[-1])
        pairer = Pairer(cfg)
        pairers.append(pairer)
        for path in files:
            _pair_file(path, pairer, cfg, want, take, skipped, reports)
    pairers[-1].end()
    take(pairers[-1])
    n_m, n_s = cfg.n_joints, cfg.sensation_size

    def stack(name: str, width: int) -> np.ndarray:
        """The rows' field as one float32 matrix, each row's own array released as it is copied
        (a camera session's frames are then held once, not twice, at the end)."""
        out = np.empty((len(rows), width), np.float32)
        for i, t in enumerate(rows):
            out[i] = getattr(t, name)
            setattr(t, name, None)
        return out
    probe_m = probe_p = None
    if held is not None and held.motor:
        probe_m = np.stack(held.motor).astype(np.float32)
        probe_p = np.stack(held.position).astype(np.float32)
    elif held is None:
        probe_m = cfg.probe_grid().astype(np.float32)
    counters: dict = {}
    for p in pairers:
        for k, v in p.counters().items():
            counters[k] = counters.get(k, 0) + v
    counters["sessions"] = len(pairers)
    counters["held_out_states"] = len(held.motor) if held is not None else 0
    return RobotBagContents(stack("m_t", n_m), stack("s_t", n_s), stack("m_t1", n_m), stack("s_t1", n_s),
                            robot_io.robot_world_description(cfg), probe_m, probe_p, counters, skipped, reports)


def _pair_file(path: Path, pairer: Pairer, cfg: RobotConfig, want: dict, take, skipped: list, reports: list) -> None:
    """Feed one bag file's raw robot topics to ``pairer`` in log-time order."""
    reader = BagReader(path)
    have = reader.topics()
    for topic, type_name in want.items():
        if topic not in have:
            raise RobotBagError(f"{path}: no {topic} topic (the robot config names it; the bag has "
                                f"{sorted(have) or 'no readable topic'})")
        if have[topic] and have[topic] != type_name:
            raise RobotBagError(f"{path}: {topic} is {have[topic]}, the robot config needs {type_name}")
    counts = {t: 0 for t in want}

    def feed(m, value) -> None:
        index = counts[m.topic]
        counts[m.topic] += 1
        try:
            if isinstance(value, ContractError):     # it did not parse: counted now, in its turn
                raise value
            _feed(pairer, cfg, m.topic, value, m.log_time_ns)
        except ContractError as exc:
            skipped.append({"bag": str(path), "topic": m.topic, "index": index, "log_time_ns": m.log_time_ns,
                            "field": exc.field, "reason": str(exc)})
        take(pairer)

    # streamed: a writer stores messages nearly in log-time order, so a reorder window of
    # REORDER_NS of log time (at most REORDER_BYTES of payload) puts them in arrival order
    # without holding the bag in memory
    heap: list = []
    seq = held = 0
    newest = None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BagDamagedWarning)
        for m, value in _decoded(reader.messages(topics=list(want), decode=False), want):
            signals.raise_if_requested()     # Ctrl-C while pairing: between two messages
            newest = m.log_time_ns if newest is None else max(newest, m.log_time_ns)
            heapq.heappush(heap, (m.log_time_ns, seq, m, value))   # seq: equal times keep file order
            seq += 1
            held += len(m.message)
            while heap and (heap[0][0] < newest - REORDER_NS or held > REORDER_BYTES):
                _, _, first, first_value = heapq.heappop(heap)
                held -= len(first.message)
                feed(first, first_value)
    while heap:
        _, _, m, value = heapq.heappop(heap)
        feed(m, value)
    reports.append({"path": str(path), "messages": counts, "damaged": reader.damaged, "error": reader.error})


def _decoded(messages: Iterable, want: dict[str, str]):
    """The messages in file order, each with its values: decoded a block at a time, a block's joint
    states and scans together (:func:`robot_io.decode_raw_many`); a block is at most DECODE_BLOCK
    messages and DECODE_BYTES of payload, so memory stays bounded with a camera."""
    block: list = []
    size = 0
    for m in messages:
        block.append(m)
        size += len(m.message)
        if len(block) >= DECODE_BLOCK or size >= DECODE_BYTES:
            yield from _decode_block(block, want)
            block, size = [], 0
    yield from _decode_block(block, want)


def _decode_block(block: list, want: dict[str, str]):
    values: list = [None] * len(block)
    by_topic: dict[str, list[int]] = {}
    for i, m in enumerate(block):
        by_topic.setdefault(m.topic, []).append(i)
    for topic, idx in by_topic.items():
        for i, v in zip(idx, robot_io.decode_raw_many([block[i].message for i in idx], want[topic])):
            values[i] = v
    return zip(block, values)


def _feed(pairer: Pairer, cfg: RobotConfig, topic: str, msg: Any, log_time: int) -> None:
    if topic == cfg.command_topic:
        if robot_io.is_hold(msg) or robot_io.is_setpoint(msg):
            return
        target, _ = robot_io.decode_command(msg, cfg.joint_names)
        out = (target < cfg.low) | (target > cfg.high)
        if out.any():
            i = int(np.flatnonzero(out)[0])
            raise ContractError(f"command[{cfg.joint_names[i]}]", float(target[i]), "outside the configured limits")
        pairer.command(target, log_time)
    elif topic == cfg.joint_state_topic:
        names, pos, vel, stamp = robot_io.joint_state_values(msg)
        pairer.joint_state(names, pos, vel, stamp, log_time)
    elif topic == cfg.sensation_topic:
        values, stamp, _ = robot_io.sensation_values(msg, cfg)
        pairer.sensation(values, stamp, log_time)
    else:
        point, stamp = robot_io.point_values(msg)
        pairer.ground_truth(point, stamp, log_time)
