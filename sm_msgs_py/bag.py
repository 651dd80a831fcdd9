"""MCAP bags in rosbag2's layout: write raw CDR as it arrived, read back even when damaged.

A bag is a **folder** as ``ros2 bag record`` leaves it (:class:`BagWriter` given a path without
``.mcap``): ``<folder>/run_0.mcap`` (``run_1.mcap``... when a later recording adds to the same
folder) beside ``metadata.yaml`` in rosbag2's format (version 9), written when the bag closes.
A path ending in ``.mcap`` writes that one file only. Readers take either: :func:`bag_files`
lists a bag's files, :class:`BagReader` and :func:`bag_summary` open a folder or a file.

Layout of each file (what ``rosbag2_storage_mcap`` writes in Jazzy; see docs/bags.md):

* header profile ``ros2``; one schema per message type, named ``pkg/msg/Type``, encoding
  ``ros2msg``, data = the full message definition (:func:`message_definition`);
* one channel per topic, message encoding ``cdr``, metadata ``offered_qos_profiles`` (YAML, the
  Jazzy string form) and ``topic_type_hash`` (``RIHS01_...``, from the wheels' type description);
* messages: log time = receive time, publish time = the publisher's source timestamp when known,
  data = the CDR payload exactly as DDS delivered it (encapsulation header included);
* a metadata record ``rosbag2`` whose ``serialized_metadata`` is the bag's metadata as YAML
  (the body of metadata.yaml), written at close, as rosbag2's ``update_metadata`` does;
* chunked (768 KiB, uncompressed, as rosbag2's default), message indexes, chunk indexes,
  statistics and summary offsets. Unlike rosbag2 the chunk CRCs are kept: they let a reader
  tell a corrupt chunk from a good one.

Crash consistency: every chunk is flushed to the file as soon as it is complete (and
:meth:`BagWriter.flush` closes the chunk in progress, which the recorder does every second),
so a writer killed with SIGKILL leaves a file whose complete chunks all read back;
:func:`repair` writes an indexed copy of such a file (``sm-bag repair``).

rclpy is imported only to deserialize and to find message classes; there is no node here.
"""
from __future__ import annotations

import atexit
import io
import json
import logging
import os
import re
import sys
import warnings
import weakref
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import import_module
from pathlib import Path
from typing import Any, Iterable, Iterator, Optional

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from . import cdr, signals

__all__ = [
    "BagDamagedWarning", "BagReader", "BagWriter", "BagMessage", "bag_file", "bag_files", "bag_summary",
    "message_definition", "message_class", "qos_to_yaml", "read_bag_metadata", "read_messages", "repair",
    "repaired_path", "type_hash",
]

log = logging.getLogger(__name__)

PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
LIBRARY = "sm_msgs_py.bag (mcap-python)"
CHUNK_SIZE = 768 * 1024  # mcap-cpp's default chunk size, which rosbag2 keeps
SEPARATOR = "=" * 80
METADATA_FILE = "metadata.yaml"
METADATA_VERSION = 9  # rosbag2 in Jazzy
FILE_STEM = "run"     # <folder>/run_<index>.mcap
ROS_DISTRO = "jazzy"
MAX_DEPTH = 50

# Field types of a .msg: the first word of a line, with an optional array suffix. Same rule as
# rosbag2_cpp's LocalMessageDefinitionSource (comments start with '#' and never match).
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES = frozenset({"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
                         "int32", "uint32", "int64", "uint64", "string"})


class BagDamagedWarning(UserWarning):
    """A bag was truncated or corrupt; the messages before the damage were still returned."""


# ---------------------------------------------------------------- type helpers
def _split(type_name: str) -> tuple[str, str, str]:
    parts = type_name.strip().split("/")
    if len(parts) == 2:
        return parts[0], "msg", parts[1]
    if len(parts) == 3:
        return parts[0], parts[1], parts[2]
    raise ValueError(f"type name {type_name!r}: expected pkg/msg/Type or pkg/Type")


def _full_name(type_name: str) -> str:
    pkg, ns, name = _split(type_name)
    return f"{pkg}/{ns}/{name}"


def _share_dirs() -> list[Path]:
    dirs = [Path(sys.prefix) / "share"]
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            dirs.append(Path(prefix) / "share")
    return dirs


def _interface_file(type_name: str, ext: str) -> Path:
    pkg, ns, name = _split(type_name)
    for share in _share_dirs():
        p = share / pkg / ns / f"{name}{ext}"
        if p.is_file():
            return p
    raise FileNotFoundError(f"no {ns}/{name}{ext} for {type_name!r} under {[str(d) for d in _share_dirs()]}")


@lru_cache(maxsize=None)
def _msg_text(type_name: str) -> str:
    # Read bytes and decode so the text is exactly the file (no newline translation).
    return _interface_file(type_name, ".msg").read_bytes().decode("utf-8")


def _dependencies(text: str, package: str) -> list[str]:
    deps = set()
    for m in _FIELD_TYPE.finditer(text):
        t = m.group(1)
        if t in _PRIMITIVES:
            continue
        deps.add(t if "/" in t else f"{package}/{t}")
    return sorted(deps)  # std::set<std::string> order, as rosbag2 iterates them


@lru_cache(maxsize=None)
def message_definition(type_name: str) -> str:
    """Full ``ros2msg`` definition of ``type_name``, byte for byte as rosbag2 (Jazzy) builds it.

    The type's .msg text, then, depth first and each dependency once (in sorted order per
    type), ``"\\n" + "=" * 80 + "\\nMSG: pkg/Type\\n"`` and that type's .msg text. The MSG line
    names the dependency as the field spells it (``std_msgs/Header``, not ``std_msgs/msg/Header``),
    with unqualified names resolved in the referring package.
    """
    seen: set[str] = set()

    def rec(name: str, depth: int) -> str:
        if depth <= 0:
            raise RecursionError(f"max recursion depth resolving the definition of {type_name}")
        text = _msg_text(name)
        out = text
        for dep in _dependencies(text, _split(name)[0]):
            if dep not in seen:
                seen.add(dep)
                out += "\n" + SEPARATOR + "\nMSG: " + dep + "\n" + rec(dep, depth - 1)
        return out

    return rec(type_name, MAX_DEPTH)


@lru_cache(maxsize=None)
def type_hash(type_name: str) -> str:
    """``RIHS01_...`` type description hash from the wheels' .json, or "" when not found."""
    full = _full_name(type_name)
    try:
        data = json.loads(_interface_file(type_name, ".json").read_text())
    except (OSError, ValueError):
        return ""
    for entry in data.get("type_hashes", []):
        if entry.get("type_name") == full:
            return str(entry.get("hash_string", ""))
    return ""


@lru_cache(maxsize=None)
def message_class(type_name: str) -> type:
    """Python class of a ROS message type (``pkg/msg/Type`` or ``pkg/Type``)."""
    pkg, ns, name = _split(type_name)
    return getattr(import_module(f"{pkg}.{ns}"), name)


def deserialize(raw: bytes, type_name: str) -> Any:
    """A CDR payload (as stored in a bag) back to its message; ContractError if it does not parse."""
    from rclpy.serialization import deserialize_message

    from .errors import ContractError
    try:
        return deserialize_message(bytes(raw), message_class(type_name))
    except Exception as exc:  # noqa: BLE001 - any failure of the C deserializer
        raise ContractError("cdr", f"{len(raw)} bytes", f"not a {type_name}: {exc}") from None


def _absolute(topic: str) -> str:
    """Bags hold absolute topic names; a relative one is taken in the root namespace."""
    return topic if topic.startswith("/") else "/" + topic


def _type_name_of(msg: Any) -> str:
    cls = type(msg)
    return f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}"


# ---------------------------------------------------------------- QoS as rosbag2 writes it
def _duration_ns(d: Any) -> int:
    if d is None:
        return 0
    return int(getattr(d, "nanoseconds", d))


def _rmw_time(ns: int) -> str:
    return f"sec: {ns // 1_000_000_000}\n    nsec: {ns % 1_000_000_000}"


def _policy(value: Any) -> str:
    key = getattr(value, "short_key", None)
    if key:
        return str(key)
    return str(value).lower()


def qos_to_yaml(profiles: Iterable[Any]) -> str:
    """``offered_qos_profiles`` text as rosbag2 Jazzy writes it (a YAML list, policy names as
    strings, durations as sec/nsec), for rclpy ``QoSProfile`` objects."""
    items = []
    for q in profiles:
        items.append(
            f"- history: {_policy(q.history)}\n"
            f"  depth: {int(q.depth)}\n"
            f"  reliability: {_policy(q.reliability)}\n"
            f"  durability: {_policy(q.durability)}\n"
            f"  deadline:\n    {_rmw_time(_duration_ns(q.deadline))}\n"
            f"  lifespan:\n    {_rmw_time(_duration_ns(q.lifespan))}\n"
            f"  liveliness: {_policy(q.liveliness)}\n"
            f"  liveliness_lease_duration:\n    {_rmw_time(_duration_ns(q.liveliness_lease_duration))}\n"
            f"  avoid_ros_namespace_conventions: {'true' if q.avoid_ros_namespace_conventions else 'false'}"
        )
    return "\n".join(items) if items else "[]"


def qos_to_dicts(profiles: Iterable[Any]) -> list[dict]:
    """The offered QoS profiles as metadata.yaml version 9 lists them (the same fields as
    :func:`qos_to_yaml`, as YAML mappings instead of one string)."""
    def t(d: Any) -> dict:
        ns = _duration_ns(d)
        return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}
    return [{"history": _policy(q.history), "depth": int(q.depth), "reliability": _policy(q.reliability),
             "durability": _policy(q.durability), "deadline": t(q.deadline), "lifespan": t(q.lifespan),
             "liveliness": _policy(q.liveliness), "liveliness_lease_duration": t(q.liveliness_lease_duration),
             "avoid_ros_namespace_conventions": bool(q.avoid_ros_namespace_conventions)} for q in profiles]


def _qos_list(qos: Any) -> list[dict]:
    """add_topic's ``qos`` argument (None, a profile, a list of them, a YAML string) as dicts."""
    import yaml
    if qos is None:
        return []
    if isinstance(qos, str):
        loaded = yaml.safe_load(qos) if qos.strip() else []
        return loaded if isinstance(loaded, list) else []
    return qos_to_dicts(qos if isinstance(qos, (list, tuple)) else [qos])


# ---------------------------------------------------------------- bag folders
def bag_files(path: str | os.PathLike) -> list[Path]:
    """The .mcap files of a bag: a .mcap file itself; for a folder, the files its metadata.yaml
    lists, or (no metadata.yaml, e.g. a recording that never closed) its ``*.mcap`` files in
    index order. FileNotFoundError when there is none."""
    p = Path(path)
    if p.is_file():
        return [p]
    if not p.is_dir():
        raise FileNotFoundError(f"bag {p} does not exist")
    meta = p / METADATA_FILE
    if meta.is_file():
        info = read_bag_metadata(p)
        files = [p / Path(f).name for f in info.get("relative_file_paths") or []]
        missing = [str(f) for f in files if not f.is_file()]
        if missing:
            raise FileNotFoundError(f"bag {p}: {METADATA_FILE} lists missing file(s) {missing}")
        if files:
            return files
    files = sorted((f for f in p.glob("*.mcap") if f.is_file()), key=_file_index)
    if not files:
        raise FileNotFoundError(f"bag directory {p} holds no .mcap file")
    return files


def _file_index(path: Path) -> tuple[int, str]:
    m = re.search(r"_(\d+)$", path.stem)
    return (int(m.group(1)) if m else -1, path.name)


def read_bag_metadata(folder: str | os.PathLike) -> dict:
    """The ``rosbag2_bagfile_information`` mapping of a bag folder's metadata.yaml."""
    import yaml
    path = Path(folder) / METADATA_FILE
    with open(path) as fh:
        data = yaml.safe_load(fh) or {}
    info = data.get("rosbag2_bagfile_information") if isinstance(data, dict) else None
    if not isinstance(info, dict):
        raise ValueError(f"{path}: no rosbag2_bagfile_information mapping")
    return info


# ---------------------------------------------------------------- writer
_open_writers: "weakref.WeakSet[BagWriter]" = weakref.WeakSet()


@atexit.register
def _close_open_writers() -> None:
    for w in list(_open_writers):
        try:
            w.close()
        except Exception:  # pragma: no cover - best effort at interpreter exit
            pass


class BagWriter:
    """Write one MCAP file in rosbag2's layout. Use as a context manager or call :meth:`close`.

    ``close`` is idempotent and safe to call from a signal handler: when it interrupts a write in
    progress it only marks the file for closing, and the write finishes it. Writers still open at
    interpreter exit are closed by an atexit hook.
    """

    def __init__(self, path: str | os.PathLike, *, chunk_size: int = CHUNK_SIZE,
                 compression: CompressionType = CompressionType.NONE, library: str = LIBRARY) -> None:
        target = Path(path)
        self.folder: Optional[Path] = None if target.suffix == ".mcap" else target
        self._previous: dict = {}
        if self.folder is not None:
            self.folder.mkdir(parents=True, exist_ok=True)
            if (self.folder / METADATA_FILE).is_file():  # a later recording adds a file to the bag
                self._previous = read_bag_metadata(self.folder)
            index = 0
            while (self.folder / f"{FILE_STEM}_{index}.mcap").exists():
                index += 1
            self.path = self.folder / f"{FILE_STEM}_{index}.mcap"
        else:
            self.path = target
            self.path.parent.mkdir(parents=True, exist_ok=True)
        self._qos: dict[str, list[dict]] = {}
        self._hashes: dict[str, str] = {}
        self._first_ns: Optional[int] = None
        self._last_ns: Optional[int] = None
        self._file: Optional[io.BufferedWriter] = open(self.path, "wb")
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=compression)
        self._writer.start(profile=PROFILE, library=library)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._types: dict[str, str] = {}
        self._sequence: dict[str, int] = {}
        self.counts: dict[str, int] = {}
        self._busy = 0
        self._close_requested = False
        self.closed = False
        _open_writers.add(self)

    # -- topics
    def add_topic(self, name: str, type_name: str, qos: Any = None, type_hash_str: Optional[str] = None,
                  schema_data: Optional[bytes] = None) -> int:
        """Declare a topic (schema + channel); ``qos`` is a QoSProfile, a list of them (the offers
        seen on the graph) or a ready YAML string; ``schema_data`` keeps a copied bag's definition.
        Returns the channel id. Idempotent per name. A relative name (``sm/transitions``) is stored
        under the root namespace (``/sm/transitions``)."""
        name = _absolute(name)
        if name in self._channels:
            if self._types[name] != _full_name(type_name):
                raise ValueError(f"topic {name} already added as {self._types[name]}, not {type_name}")
            return self._channels[name]
        self._check_open()
        full = _full_name(type_name)
        self._busy += 1
        try:
            if full not in self._schemas:
                data = schema_data if schema_data is not None else message_definition(full).encode("utf-8")
                self._schemas[full] = self._writer.register_schema(name=full, encoding=SCHEMA_ENCODING, data=data)
            if qos is None:
                qos_text = ""
            elif isinstance(qos, str):
                qos_text = qos
            elif isinstance(qos, (list, tuple)):
                qos_text = qos_to_yaml(qos)
            else:
                qos_text = qos_to_yaml([qos])
            th = type_hash(full) if type_hash_str is None else type_hash_str
            self._qos[name] = _qos_list(qos)
            self._hashes[name] = th
            cid = self._writer.register_channel(
                topic=name, message_encoding=MESSAGE_ENCODING, schema_id=self._schemas[full],
                metadata={"offered_qos_profiles": qos_text, "topic_type_hash": th})
            self._channels[name] = cid
            self._types[name] = full
            self._sequence[name] = 0
            self.counts[name] = 0
            return cid
        finally:
            self._done()

    @property
    def topics(self) -> dict[str, str]:
        return dict(self._types)

    # -- messages
    def write_raw(self, topic: str, cdr_bytes: bytes, log_time_ns: int, publish_time_ns: Optional[int] = None) -> None:
        """Store CDR bytes exactly as given (as a raw subscription delivered them)."""
        topic = _absolute(topic)
        if topic not in self._channels:
            raise KeyError(f"topic {topic} was not added (call add_topic first)")
        self._check_open()
        self._busy += 1
        try:
            self._sequence[topic] += 1
            before = self._file.tell()
            self._writer.add_message(
                channel_id=self._channels[topic], log_time=int(log_time_ns), data=bytes(cdr_bytes),
                publish_time=int(log_time_ns if publish_time_ns is None else publish_time_ns),
                sequence=self._sequence[topic] & 0xFFFFFFFF)
            self.counts[topic] += 1
            t = int(log_time_ns)
            self._first_ns = t if self._first_ns is None else min(self._first_ns, t)
            self._last_ns = t if self._last_ns is None else max(self._last_ns, t)
            if self._file.tell() != before:  # a chunk was completed: put it on disk (crash consistency)
                self._file.flush()
        finally:
            self._done()

    def flush(self) -> None:
        """Close the chunk in progress and hand everything to the OS: a SIGKILL from now on loses
        nothing written so far (the file just lacks its summary; :func:`repair` adds one)."""
        if self.closed or self._close_requested:
            return
        self._busy += 1
        try:
            self._writer.flush()
        finally:
            self._done()

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """An MCAP metadata record (e.g. the recorder's completeness report), indexed in the summary."""
        self._check_open()
        self._busy += 1
        try:
            self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})
        finally:
            self._done()

    def write(self, topic: str, msg: Any, log_time_ns: int, publish_time_ns: Optional[int] = None) -> None:
        """Serialize ``msg`` with :func:`sm_msgs_py.cdr.serialize` (what DDS would deliver) and store it;
        adds the topic (without QoS) on first use."""
        topic = _absolute(topic)
        if topic not in self._channels:
            self.add_topic(topic, _type_name_of(msg))
        self.write_raw(topic, cdr.serialize(msg), log_time_ns, publish_time_ns)

    # -- closing
    def _check_open(self) -> None:
        if self.closed or self._close_requested:
            raise ValueError(f"bag {self.path} is closed")

    def _done(self) -> None:
        self._busy -= 1
        if self._busy == 0 and self._close_requested:
            self._finish()

    def close(self) -> None:
        """Write the summary (schemas, channels, statistics, indexes) and close the file."""
        if self.closed:
            return
        if self._busy:
            self._close_requested = True  # a signal handler interrupted a write: finish after it
            return
        self._finish()

    def _finish(self) -> None:
        if self.closed:
            return
        self.closed = True
        _open_writers.discard(self)
        try:
            info = self.metadata()
            try:  # the rosbag2 metadata record, as rosbag2_storage_mcap's update_metadata writes it
                import yaml
                self._writer.add_metadata("rosbag2", {"serialized_metadata": yaml.safe_dump(
                    info, sort_keys=False, default_flow_style=False)})
            except Exception as exc:  # noqa: BLE001 - the messages matter more than this record
                log.warning(f"{self.path}: rosbag2 metadata record not written: {exc}")
            self._writer.finish()
        finally:
            if self._file is not None:
                self._file.flush()
                try:
                    os.fsync(self._file.fileno())
                except OSError:
                    pass
                self._file.close()
                self._file = None
        if self.folder is not None:
            self._write_metadata_file(info)

    # -- metadata
    def _file_info(self) -> dict:
        count = sum(self.counts.values())
        start = self._first_ns if self._first_ns is not None else 0
        duration = (self._last_ns - self._first_ns) if self._first_ns is not None else 0
        return {"path": self.path.name, "starting_time": {"nanoseconds_since_epoch": start},
                "duration": {"nanoseconds": duration}, "message_count": count}

    def metadata(self) -> dict:
        """The bag's metadata in rosbag2's format (version 9): the body of metadata.yaml. In a
        folder that already held a bag, the earlier files and their counts are included."""
        prev = self._previous
        files = [f for f in (prev.get("files") or []) if isinstance(f, dict)] + [self._file_info()]
        topics: dict[str, dict] = {}
        for entry in prev.get("topics_with_message_count") or []:
            meta = dict(entry.get("topic_metadata") or {})
            if meta.get("name"):
                topics[meta["name"]] = {"topic_metadata": meta, "message_count": int(entry.get("message_count", 0))}
        for name, type_name in self._types.items():
            old = topics.get(name)
            meta = {"name": name, "type": type_name, "serialization_format": MESSAGE_ENCODING,
                    "offered_qos_profiles": self._qos.get(name, []), "type_description_hash": self._hashes.get(name, "")}
            topics[name] = {"topic_metadata": meta, "message_count": self.counts[name] + (old["message_count"] if old else 0)}
        timed = [f for f in files if f["message_count"]]
        start = min((f["starting_time"]["nanoseconds_since_epoch"] for f in timed), default=0)
        end = max((f["starting_time"]["nanoseconds_since_epoch"] + f["duration"]["nanoseconds"] for f in timed),
                  default=start)
        return {
            "version": METADATA_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": end - start},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": sum(f["message_count"] for f in files),
            "topics_with_message_count": list(topics.values()),
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [f["path"] for f in files],
            "files": files,
            "custom_data": None,
            "ros_distro": ROS_DISTRO,
        }

    def _write_metadata_file(self, info: dict) -> None:
        """``<folder>/metadata.yaml``, replaced atomically (a reader never sees half of it)."""
        import yaml
        assert self.folder is not None
        tmp = self.folder / (METADATA_FILE + ".tmp")
        tmp.write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False,
                                      default_flow_style=False))
        os.replace(tmp, self.folder / METADATA_FILE)

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


# ---------------------------------------------------------------- reader
@dataclass
class BagMessage:
    topic: str
    type_name: str
    log_time_ns: int
    message: Any  # decoded message, or the CDR bytes when decode=False
    publish_time_ns: int = 0

    def __iter__(self):  # unpack as (topic, type_name, log_time_ns, message)
        return iter((self.topic, self.type_name, self.log_time_ns, self.message))


@dataclass
class _Scan:
    yielded: int = 0
    skipped_undecodable: int = 0
    damaged: bool = False
    error: str = ""
    per_topic: dict = field(default_factory=dict)


class BagReader:
    """Read an MCAP bag in file order (= receive order for bags this project writes).

    Messages are read with mcap's non-seeking stream reader with chunk CRCs checked, so a bag
    without summary or index reads the same as a complete one. On damage (truncated file, corrupt
    chunk, bad record) iteration stops after the last intact message with a
    :class:`BagDamagedWarning`; :attr:`damaged`, :attr:`error` and :attr:`lost` (messages the
    summary says the bag holds but that could not be read, ``None`` when the summary is gone)
    describe what happened.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        if self.path.is_dir():  # a bag folder: its one file (bag_files for a folder of several)
            files = bag_files(self.path)
            if len(files) > 1:
                raise ValueError(f"bag {self.path} has {len(files)} files {[f.name for f in files]}: "
                                 "open each of bag_files() (bag_summary and replay take the folder)")
            self.path = files[0]
        if not self.path.is_file():
            raise FileNotFoundError(str(self.path))
        self._scan = _Scan()
        self._summary_counts: Optional[dict[str, int]] = None
        self._summary_error = ""
        self._summary = self._read_summary()

    # -- summary
    def _read_summary(self):
        try:
            with open(self.path, "rb") as f:
                summary = make_reader(f).get_summary()
        except Exception as exc:  # noqa: BLE001 - any library error means "no usable summary"
            self._summary_error = f"{type(exc).__name__}: {exc}"
            return None
        if summary is not None and summary.statistics is not None:
            counts = {}
            for cid, ch in summary.channels.items():
                counts[ch.topic] = counts.get(ch.topic, 0) + summary.statistics.channel_message_counts.get(cid, 0)
            self._summary_counts = counts
        return summary

    @property
    def indexed(self) -> bool:
        """True when the file has a readable summary with chunk indexes and statistics."""
        s = self._summary
        return bool(s is not None and s.statistics is not None and (s.chunk_indexes or s.statistics.message_count == 0))

    @property
    def damaged(self) -> bool:
        return self._scan.damaged

    @property
    def error(self) -> str:
        return self._scan.error

    @property
    def lost(self) -> Optional[int]:
        """Messages known to be in the bag but not returned by the last full read (None: unknown)."""
        if self._summary_counts is None:
            return None if self._scan.damaged else self._scan.skipped_undecodable
        total = sum(self._summary_counts.get(t, 0) for t in self._scan.per_topic) if self._scan.per_topic \
            else sum(self._summary_counts.values())
        return max(0, total - self._scan.yielded) + self._scan.skipped_undecodable

    def topics(self) -> dict[str, str]:
        """topic -> type, from the summary, or from a scan when the summary is missing."""
        if self._summary is not None:
            return {ch.topic: self._summary.schemas[ch.schema_id].name if ch.schema_id in self._summary.schemas else ""
                    for ch in self._summary.channels.values()}
        return {t: ty for t, ty, _ in self._scan_channels()}

    def _scan_records(self):
        """Every record up to the first damage, by a plain scan (no summary needed)."""
        try:
            with open(self.path, "rb") as f:
                yield from StreamReader(f, validate_crcs=True, record_size_limit=self._size_limit()).records
        except Exception:  # noqa: BLE001 - damage: keep what was read
            return

    def _scan_channels(self):
        schemas, channels = self.schemas_and_channels()
        return [(ch.topic, schemas[ch.schema_id].name if ch.schema_id in schemas else "", ch.id)
                for ch in channels.values()]

    def metadata(self) -> dict[str, dict[str, str]]:
        """The file's MCAP metadata records by name (e.g. ``sm_recorder``: what was not recorded);
        read by scanning, so a bag without summary still gives those written before the damage."""
        return {rec.name: dict(rec.metadata) for rec in self._scan_records() if isinstance(rec, Metadata)}

    def schemas_and_channels(self) -> tuple[dict[int, Schema], dict[int, Channel]]:
        """Every schema and channel record before any damage (what :func:`repair` copies)."""
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        for rec in self._scan_records():
            if isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                channels[rec.id] = rec
        return schemas, channels

    def _size_limit(self) -> int:
        return max(1024, self.path.stat().st_size)

    # -- messages
    def messages(self, topics: Optional[Iterable[str]] = None, decode: bool = True) -> Iterator[BagMessage]:
        """Yield every intact message (optionally only on ``topics``), in file order."""
        wanted = {_absolute(t) for t in topics} if topics is not None else None
        scan = self._scan = _Scan(per_topic={t: 0 for t in wanted} if wanted else {})
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        classes: dict[int, Optional[type]] = {}
        if decode:
            from rclpy.serialization import deserialize_message
        try:
            with open(self.path, "rb") as f:
                reader = StreamReader(f, validate_crcs=True, record_size_limit=self._size_limit())
                for rec in reader.records:
                    if isinstance(rec, Schema):
                        schemas[rec.id] = rec
                    elif isinstance(rec, Channel):
                        channels[rec.id] = rec
                    elif isinstance(rec, Message):
                        ch = channels.get(rec.channel_id)
                        if ch is None:
                            raise McapError(f"message on unknown channel {rec.channel_id}")
                        if wanted is not None and ch.topic not in wanted:
                            continue
                        schema = schemas.get(ch.schema_id)
                        type_name = schema.name if schema is not None else ""
                        payload: Any = rec.data
                        if decode:
                            if rec.channel_id not in classes:
                                try:
                                    classes[rec.channel_id] = message_class(type_name)
                                except Exception:  # noqa: BLE001
                                    classes[rec.channel_id] = None
                            cls = classes[rec.channel_id]
                            try:
                                if cls is None:
                                    raise TypeError(f"no message class for {type_name!r}")
                                payload = deserialize_message(rec.data, cls)
                            except Exception as exc:  # noqa: BLE001
                                scan.skipped_undecodable += 1
                                warnings.warn(f"{self.path}: message on {ch.topic} at {rec.log_time} not "
                                              f"decodable as {type_name}: {exc}", BagDamagedWarning, stacklevel=2)
                                continue
                        scan.yielded += 1
                        scan.per_topic[ch.topic] = scan.per_topic.get(ch.topic, 0) + 1
                        yield BagMessage(ch.topic, type_name, rec.log_time, payload, rec.publish_time)
        except GeneratorExit:
            raise
        except Exception as exc:  # noqa: BLE001 - damage: keep what was read, say what happened
            scan.damaged = True
            scan.error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
            lost = self.lost
            more = f"; {lost} message(s) lost" if lost else ("" if lost == 0 else "; unknown number of messages lost")
            msg = f"{self.path}: damaged bag ({scan.error}) after {scan.yielded} intact message(s){more}"
            log.warning(msg)
            warnings.warn(msg, BagDamagedWarning, stacklevel=2)

    def __iter__(self) -> Iterator[BagMessage]:
        return self.messages()

    def summary(self) -> dict:
        """topics, types, message counts, whether indexed, damage (scans the file when needed)."""
        counts: dict[str, int] = {}
        types: dict[str, str] = {}
        scanned = False
        if self._summary_counts is None:
            # No usable statistics: count by reading (damage stops the count, and is reported).
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", BagDamagedWarning)
                for m in self.messages(decode=False):
                    counts[m.topic] = counts.get(m.topic, 0) + 1
                    types[m.topic] = m.type_name
            scanned = True
            for t, ty, _ in self._scan_channels():
                types.setdefault(t, ty)
                counts.setdefault(t, 0)
        else:
            counts = dict(self._summary_counts)
            types = self.topics()
        s = self._summary
        stats = s.statistics if s is not None else None
        return {
            "path": str(self.path),
            "indexed": self.indexed,
            "profile": self._profile(),
            "topics": sorted(types),
            "types": types,
            "message_counts": counts,
            "message_count": sum(counts.values()),
            "start_time_ns": stats.message_start_time if stats else None,
            "end_time_ns": stats.message_end_time if stats else None,
            "chunk_count": stats.chunk_count if stats else None,
            "damaged": self.damaged if scanned else False,
            "error": (self.error if scanned else "") or self._summary_error,
        }

    def _profile(self) -> str:
        try:
            with open(self.path, "rb") as f:
                return make_reader(f).get_header().profile
        except Exception:  # noqa: BLE001
            return ""


def bag_file(path: str | os.PathLike) -> Path:
    """The first (for a one-file bag: the) .mcap file of a bag file or folder."""
    return bag_files(path)[0]


def repaired_path(path: str | os.PathLike) -> Path:
    """Where ``sm-bag repair`` writes by default: beside the input, in ``repaired/`` (a file
    ``run.mcap`` -> ``repaired/run.mcap``; a bag folder -> the bag folder ``<folder>/repaired/``,
    with its own metadata.yaml). A sub-folder, so the copy is never read as part of the bag."""
    src = Path(path)
    return src / "repaired" if src.is_dir() else src.parent / "repaired" / src.name


def repair(src: str | os.PathLike, dst: str | os.PathLike | None = None) -> dict:
    """Write an indexed copy of a (possibly damaged) bag: every intact message, in file order,
    with the original schemas, channels (QoS, type hash), log and publish times and metadata,
    then a fresh summary. Returns what was kept and what was lost."""
    src_file = Path(src)
    if not src_file.is_file():
        raise FileNotFoundError(f"repair: {src_file} is not a bag file (for a folder, repair each of bag_files())")
    out = Path(dst) if dst is not None else repaired_path(src_file)
    if out.resolve() == src_file.resolve() or out.resolve() == src_file.parent.resolve():
        raise ValueError(f"repair: the output {out} is the input or its folder; choose another path")
    reader = BagReader(src_file)
    schemas, channels = reader.schemas_and_channels()
    kept: dict[str, int] = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BagDamagedWarning)
        with BagWriter(out) as writer:
            for ch in channels.values():
                schema = schemas.get(ch.schema_id)
                if schema is None:
                    continue
                writer.add_topic(ch.topic, schema.name, qos=ch.metadata.get("offered_qos_profiles", ""),
                                 type_hash_str=ch.metadata.get("topic_type_hash", ""), schema_data=schema.data)
            interrupted = False
            for m in reader.messages(decode=False):
                if signals.requested():      # Ctrl-C: the copy so far is closed and indexed, and says so
                    interrupted = True
                    break
                if m.topic not in writer.topics:
                    continue
                writer.write_raw(m.topic, m.message, m.log_time_ns, m.publish_time_ns)
                kept[m.topic] = kept.get(m.topic, 0) + 1
            for name, data in reader.metadata().items():
                if name != "rosbag2":  # the copy gets its own, written on close
                    writer.add_metadata(name, data)
            report = {"source": str(src_file), "output": str(writer.path), "messages": sum(kept.values()),
                      "message_counts": kept, "source_damaged": reader.damaged, "source_error": reader.error,
                      "source_indexed": reader.indexed, "interrupted": interrupted}
            writer.add_metadata("sm_bag.repair", {k: json.dumps(v) for k, v in report.items()})
    return report


def main(argv: Optional[list[str]] = None) -> int:
    """``sm-bag info BAG`` (JSON summary) and ``sm-bag repair BAG [-o OUT]`` (indexed copy)."""
    import argparse

    signals.install()  # Ctrl-C during a repair: a request the copy loop checks

    ap = argparse.ArgumentParser(prog="sm-bag", description="inspect and repair the project's MCAP bags")
    sub = ap.add_subparsers(dest="command", required=True)
    info = sub.add_parser("info", help="topics, counts, whether indexed or damaged (JSON)")
    info.add_argument("bag", help=".mcap file or bag folder")
    rep = sub.add_parser("repair", help="write an indexed copy of every intact message of a damaged bag")
    rep.add_argument("bag", help=".mcap file or bag folder (every .mcap in it)")
    rep.add_argument("-o", "--output", help="output: a .mcap for a file, a bag folder for a folder (default: "
                                            "repaired/ beside the input)")
    args = ap.parse_args(argv)
    try:
        if args.command == "info":
            r = BagReader(bag_file(args.bag))
            print(json.dumps({**r.summary(), "metadata": r.metadata()}, indent=2))
            return 0
        files = bag_files(args.bag)
        out = args.output or repaired_path(args.bag)
        if Path(args.bag).is_dir():  # a bag folder: the copy is a bag folder too (files + metadata.yaml)
            if Path(out).exists() and any(Path(out).iterdir()):
                raise ValueError(f"{out} already exists; remove it or choose --output")
        elif len(files) > 1:
            raise ValueError(f"{args.bag} holds {len(files)} files")
        reports = []
        for f in files:
            if signals.requested():
                break
            reports.append(repair(f, out))
    except (OSError, ValueError) as exc:
        print(f"sm-bag {args.command}: {exc}", file=sys.stderr)
        return 1
    for report in reports:
        lost = "" if not report["source_damaged"] else f"; the source was damaged ({report['source_error']})"
        print(f"sm-bag repair: wrote {report['output']}: {report['messages']} message(s) on "
              f"{len(report['message_counts'])} topic(s){lost}"
              + ("; INTERRUPTED: the copy holds only the messages before the stop" if report["interrupted"] else ""))
    if signals.requested():
        print(f"sm-bag repair: interrupted after {len(reports)} of {len(files)} file(s); the copy is incomplete",
              file=sys.stderr)
        return 130
    return 0


def read_messages(path: str | os.PathLike, topics: Optional[Iterable[str]] = None,
                  decode: bool = True) -> Iterator[tuple[str, str, int, Any]]:
    """Yield ``(topic, type_name, log_time_ns, message_or_bytes)`` for every intact message."""
    for m in BagReader(path).messages(topics, decode):
        yield m.topic, m.type_name, m.log_time_ns, m.message


def bag_summary(path: str | os.PathLike) -> dict:
    """See :meth:`BagReader.summary`; for a folder of several files, their sums (``files``:
    each file's own summary)."""
    files = bag_files(path)
    if len(files) == 1:
        out = BagReader(files[0]).summary()
        if Path(path).is_dir():
            out["folder"] = str(path)
        return out
    parts = [BagReader(f).summary() for f in files]
    counts: dict[str, int] = {}
    types: dict[str, str] = {}
    for part in parts:
        for t, n in part["message_counts"].items():
            counts[t] = counts.get(t, 0) + n
        types.update(part["types"])
    starts = [p["start_time_ns"] for p in parts if p["start_time_ns"] is not None]
    ends = [p["end_time_ns"] for p in parts if p["end_time_ns"] is not None]
    return {"path": str(path), "folder": str(path), "files": parts, "indexed": all(p["indexed"] for p in parts),
            "profile": parts[0]["profile"], "topics": sorted(types), "types": types, "message_counts": counts,
            "message_count": sum(counts.values()), "start_time_ns": min(starts) if starts else None,
            "end_time_ns": max(ends) if ends else None,
            "chunk_count": sum(p["chunk_count"] or 0 for p in parts),
            "damaged": any(p["damaged"] for p in parts), "error": "; ".join(p["error"] for p in parts if p["error"])}


if __name__ == "__main__":
    raise SystemExit(main())
