"""An indexed copy of a damaged bag: every intact message, with its schemas, channels, times
and metadata (``sm-bag repair``)."""
from __future__ import annotations

import json
import os
import warnings
from pathlib import Path

from .. import signals
from .errors import BagError, BagNotFoundError
from .folder import repaired_path
from .reader import BagDamagedWarning, BagReader
from .writer import BagWriter

def repair(src: str | os.PathLike, dst: str | os.PathLike | None = None) -> dict:
    """Write an indexed copy of a (possibly damaged) bag: every intact message, in file order,
    with the original schemas, channels (QoS, type hash), log and publish times and metadata,
    then a fresh summary. Returns what was kept and what was lost."""
    src_file = Path(src)
    if not src_file.is_file():
        raise BagNotFoundError(f"repair: {src_file} is not a bag file (for a folder, repair each of bag_files())")
    out = Path(dst) if dst is not None else repaired_path(src_file)
    if out.resolve() == src_file.resolve() or out.resolve() == src_file.parent.resolve():
        raise BagError(f"repair: the output {out} is the input or its folder; choose another path")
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
