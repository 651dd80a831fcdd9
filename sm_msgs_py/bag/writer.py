"""Writing a bag: raw CDR as it arrived, in rosbag2's MCAP layout, crash-consistent chunk by chunk,
with metadata.yaml at close."""
from __future__ import annotations

import atexit
import io
import logging
import os
import weakref
from pathlib import Path
from typing import Any, Optional

from mcap.writer import CompressionType, Writer

from .. import cdr
from .errors import BagError, BagTopicError
from .folder import FILE_STEM, METADATA_FILE, METADATA_VERSION, ROS_DISTRO, read_bag_metadata
from .qos import _qos_list, qos_to_yaml
from .types import _absolute, full_name, _type_name_of, message_definition, type_hash

log = logging.getLogger("sm_msgs_py.bag")

PROFILE = "ros2"


SCHEMA_ENCODING = "ros2msg"


MESSAGE_ENCODING = "cdr"


LIBRARY = "sm_msgs_py.bag (mcap-python)"


CHUNK_SIZE = 768 * 1024  # mcap-cpp's default chunk size, which rosbag2 keeps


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
            if self._types[name] != full_name(type_name):
                raise BagTopicError(f"{self.path}: topic {name} already added as {self._types[name]}, not {type_name}")
            return self._channels[name]
        self._check_open()
        full = full_name(type_name)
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
            raise BagTopicError(f"{self.path}: topic {topic} was not added (call add_topic first)")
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
            raise BagError(f"bag {self.path} is closed")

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
