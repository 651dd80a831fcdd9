"""Reading a bag back, damage-tolerant: a file, or a folder of several files merged in log-time
order (what ``ros2 bag record --max-bag-size`` leaves)."""
from __future__ import annotations

import heapq
import io
import logging
import os
import struct
import warnings
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator, Optional

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Metadata, Schema
from mcap.stream_reader import StreamReader

from .errors import BagFormatError, BagNotFoundError
from .folder import bag_files
from .types import _absolute, message_class

log = logging.getLogger("sm_msgs_py.bag")

_RECORD = struct.Struct("<BQ")           # opcode, length
_MESSAGE = struct.Struct("<HIQQ")        # channel id, sequence, log time, publish time
_CHUNK = struct.Struct("<QQQII")         # start, end, uncompressed size, uncompressed CRC, compression's length
_U32, _U64 = struct.Struct("<I"), struct.Struct("<Q")
MAGIC = b"\x89MCAP0\r\n"


def _chunk_data(body: bytes) -> bytes:
    """A chunk record's records, decompressed and checked against its CRC (mcap's rules)."""
    start, _, size, want_crc, n = _CHUNK.unpack_from(body)
    compression = body[32:32 + n].decode()
    (length,) = _U64.unpack_from(body, 32 + n)
    data = memoryview(body)[40 + n:40 + n + length]
    if len(data) < length:
        raise McapError(f"chunk at log time {start}: {length} bytes of records declared, {len(data)} there")
    if compression == "zstd":
        import zstandard
        data = zstandard.decompress(data, size)
    elif compression == "lz4":
        import lz4.frame
        data = lz4.frame.decompress(data)
    elif compression == "":
        data = bytes(data)
    else:
        raise McapError(f"chunk at log time {start}: compression {compression!r} is not supported")
    if want_crc != 0 and zlib.crc32(data) != want_crc:
        raise McapError(f"chunk at log time {start}: CRC {zlib.crc32(data):#010x}, the chunk says {want_crc:#010x}")
    return data


def _chunk_records(body: bytes) -> Iterator:
    """A chunk's schemas and channels (mcap's records) and its messages as plain tuples
    (channel id, log time, publish time, payload)."""
    data = _chunk_data(body)
    pos, end = 0, len(data)
    record, message = _RECORD.unpack_from, _MESSAGE.unpack_from
    while pos < end:
        if pos + 9 > end:
            raise McapError(f"a chunk's record header cut at byte {pos} of {end}")
        opcode, length = record(data, pos)
        start, pos = pos + 9, pos + 9 + length
        if pos > end:
            raise McapError(f"a chunk's record of {length} bytes at byte {start - 9} runs past its end ({end} bytes)")
        if opcode == Opcode.MESSAGE:
            cid, _, log_time, publish_time = message(data, start)
            yield cid, log_time, publish_time, data[start + 22:pos]
        elif opcode in (Opcode.CHANNEL, Opcode.SCHEMA):
            stream = ReadDataStream(io.BytesIO(data[start:pos]))
            yield Channel.read(stream) if opcode == Opcode.CHANNEL else Schema.read(stream)


class BagDamagedWarning(UserWarning):
    """A bag was truncated or corrupt; the messages before the damage were still returned."""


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
        self._parts: list[BagReader] = []
        if self.path.is_dir():  # a bag folder: its one file, or each of several read as one bag
            files = bag_files(self.path)
            if len(files) > 1:
                self._parts = [BagReader(f) for f in files]
                self._scan = _Scan()
                self._summary = None
                return
            self.path = files[0]
        if not self.path.is_file():
            raise BagNotFoundError(f"bag {self.path} does not exist")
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
    def files(self) -> list[Path]:
        """The bag's .mcap files (one, or a folder's several)."""
        return [p.path for p in self._parts] if self._parts else [self.path]

    @property
    def indexed(self) -> bool:
        """True when the file has a readable summary with chunk indexes and statistics."""
        if self._parts:
            return all(p.indexed for p in self._parts)
        s = self._summary
        return bool(s is not None and s.statistics is not None and (s.chunk_indexes or s.statistics.message_count == 0))

    @property
    def damaged(self) -> bool:
        return any(p.damaged for p in self._parts) if self._parts else self._scan.damaged

    @property
    def error(self) -> str:
        if self._parts:
            return "; ".join(f"{p.path.name}: {p.error}" for p in self._parts if p.error)
        return self._scan.error

    @property
    def lost(self) -> Optional[int]:
        """Messages known to be in the bag but not returned by the last full read (None: unknown)."""
        if self._parts:
            parts = [p.lost for p in self._parts]
            return None if any(x is None for x in parts) else sum(parts)
        if self._summary_counts is None:
            return None if self._scan.damaged else self._scan.skipped_undecodable
        total = sum(self._summary_counts.get(t, 0) for t in self._scan.per_topic) if self._scan.per_topic \
            else sum(self._summary_counts.values())
        return max(0, total - self._scan.yielded) + self._scan.skipped_undecodable

    def topics(self) -> dict[str, str]:
        """topic -> type, from the summary, or from a scan when the summary is missing."""
        if self._parts:
            return {t: ty for p in self._parts for t, ty in p.topics().items()}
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
        read by scanning, so a bag without summary still gives those written before the damage. For
        a folder of several files: each name's record from the last file that has one."""
        if self._parts:
            return {name: data for p in self._parts for name, data in p.metadata().items()}
        return {rec.name: dict(rec.metadata) for rec in self._scan_records() if isinstance(rec, Metadata)}

    def schemas_and_channels(self) -> tuple[dict[int, Schema], dict[int, Channel]]:
        """Every schema and channel record before any damage (what :func:`repair` copies); per file
        (their ids are a file's own)."""
        if self._parts:
            raise BagFormatError(f"bag {self.path} has {len(self._parts)} files: schemas and channels are per file "
                                 f"(open each of {[p.path.name for p in self._parts]})")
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
        """Yield every intact message (optionally only on ``topics``), in file order; a folder of
        several files in log-time order (equal times: the earlier file's first), streamed."""
        if self._parts:
            topics = list(topics) if topics is not None else None
            yield from heapq.merge(*(p.messages(topics, decode) for p in self._parts), key=lambda m: m.log_time_ns)
            return
        wanted = {_absolute(t) for t in topics} if topics is not None else None
        scan = self._scan = _Scan(per_topic={t: 0 for t in wanted} if wanted else {})
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        classes: dict[int, Optional[type]] = {}
        if decode:
            from rclpy.serialization import deserialize_message
        try:
            with open(self.path, "rb") as f:
                for rec in self._records(f):
                    if type(rec) is tuple:
                        cid, log_time, publish_time, payload = rec
                        ch = channels.get(cid)
                        if ch is None:
                            raise McapError(f"message on unknown channel {cid}")
                        if wanted is not None and ch.topic not in wanted:
                            continue
                        schema = schemas.get(ch.schema_id)
                        type_name = schema.name if schema is not None else ""
                        if decode:
                            if cid not in classes:
                                try:
                                    classes[cid] = message_class(type_name)
                                except Exception:  # noqa: BLE001
                                    classes[cid] = None
                            cls = classes[cid]
                            try:
                                if cls is None:
                                    raise TypeError(f"no message class for {type_name!r}")
                                payload = deserialize_message(payload, cls)
                            except Exception as exc:  # noqa: BLE001
                                scan.skipped_undecodable += 1
                                warnings.warn(f"{self.path}: message on {ch.topic} at {log_time} not "
                                              f"decodable as {type_name}: {exc}", BagDamagedWarning, stacklevel=2)
                                continue
                        scan.yielded += 1
                        scan.per_topic[ch.topic] = scan.per_topic.get(ch.topic, 0) + 1
                        yield BagMessage(ch.topic, type_name, log_time, payload, publish_time)
                    elif isinstance(rec, Schema):
                        schemas[rec.id] = rec
                    elif isinstance(rec, Channel):
                        channels[rec.id] = rec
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

    def _records(self, f) -> Iterator:
        """Schemas, channels and messages (as (channel id, log time, publish time, payload)) in
        file order, up to the data section's end, every CRC checked as mcap's stream reader checks
        them; read here record by record (mcap's reader parses every message index entry and builds
        each message through a stream object: most of the offline pairing's reading time)."""
        limit = self._size_limit()
        magic = f.read(len(MAGIC))
        if magic != MAGIC:
            raise McapError(f"not an MCAP file (starts with {magic[:8]!r})")
        crc = zlib.crc32(magic)
        while True:
            head = f.read(9)
            if len(head) < 9:
                raise McapError(f"the file ends inside a record header at byte {f.tell() - len(head)}")
            opcode, length = _RECORD.unpack(head)
            if length > limit:
                raise McapError(f"record of opcode {opcode:#x} at byte {f.tell() - 9} claims {length} bytes, "
                                f"more than the file")
            body = f.read(length)
            if len(body) < length:
                raise McapError(f"the file ends inside a record of {length} bytes at byte {f.tell() - len(body) - 9}")
            if opcode == Opcode.FOOTER:      # the summary read to its end: a cut file is damaged
                if f.read(len(MAGIC)) != MAGIC:
                    raise McapError("the file ends before its closing magic")
                return
            if crc is None:                  # in the summary section: nothing more to yield
                continue
            if opcode == Opcode.DATA_END:
                (data_crc,) = _U32.unpack_from(body)
                if data_crc and data_crc != crc:
                    raise McapError(f"data section CRC {crc:#010x}, the file says {data_crc:#010x}")
                crc = None
                continue
            crc = zlib.crc32(body, zlib.crc32(head, crc))
            if opcode == Opcode.CHUNK:
                yield from _chunk_records(body)
            elif opcode == Opcode.MESSAGE:
                cid, _, log_time, publish_time = _MESSAGE.unpack_from(body)
                yield cid, log_time, publish_time, body[22:]
            elif opcode in (Opcode.CHANNEL, Opcode.SCHEMA):
                stream = ReadDataStream(io.BytesIO(body))
                yield Channel.read(stream) if opcode == Opcode.CHANNEL else Schema.read(stream)

    def __iter__(self) -> Iterator[BagMessage]:
        return self.messages()

    def summary(self) -> dict:
        """topics, types, message counts, whether indexed, damage (scans the file when needed); for a
        folder of several files their sums (``files``: each file's own)."""
        if self._parts:
            return _sum_summaries(self.path, [p.summary() for p in self._parts])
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


def _sum_summaries(folder: Path, parts: list[dict]) -> dict:
    counts: dict[str, int] = {}
    types: dict[str, str] = {}
    for part in parts:
        for t, n in part["message_counts"].items():
            counts[t] = counts.get(t, 0) + n
        types.update(part["types"])
    starts = [p["start_time_ns"] for p in parts if p["start_time_ns"] is not None]
    ends = [p["end_time_ns"] for p in parts if p["end_time_ns"] is not None]
    return {"path": str(folder), "folder": str(folder), "files": parts, "indexed": all(p["indexed"] for p in parts),
            "profile": parts[0]["profile"], "topics": sorted(types), "types": types, "message_counts": counts,
            "message_count": sum(counts.values()), "start_time_ns": min(starts) if starts else None,
            "end_time_ns": max(ends) if ends else None,
            "chunk_count": sum(p["chunk_count"] or 0 for p in parts),
            "damaged": any(p["damaged"] for p in parts), "error": "; ".join(p["error"] for p in parts if p["error"])}
