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

The package, one concern a module: :mod:`.types` (definitions, hashes, classes), :mod:`.qos`,
:mod:`.folder` (files and metadata.yaml), :mod:`.writer`, :mod:`.reader` (one file, or a folder of
several in log-time order), :mod:`.repair`, :mod:`.cli` (``sm-bag``) and :mod:`.errors`
(:class:`BagError` and its kinds, naming the file and the record).
"""
from __future__ import annotations

from .cli import bag_summary, main, read_messages
from .errors import BagError, BagFormatError, BagNotFoundError, BagTopicError
from .folder import FILE_STEM, METADATA_FILE, METADATA_VERSION, bag_file, bag_files, read_bag_metadata, repaired_path
from .qos import qos_to_dicts, qos_to_yaml
from .reader import BagDamagedWarning, BagMessage, BagReader
from .repair import repair
from .types import _interface_file, _type_name_of, deserialize, full_name, message_class, message_definition, type_hash
from .writer import CHUNK_SIZE, LIBRARY, MESSAGE_ENCODING, PROFILE, SCHEMA_ENCODING, BagWriter

__all__ = [
    "BagDamagedWarning", "BagError", "BagFormatError", "BagMessage", "BagNotFoundError", "BagReader", "BagTopicError",
    "BagWriter", "CHUNK_SIZE", "FILE_STEM", "LIBRARY", "MESSAGE_ENCODING", "METADATA_FILE", "METADATA_VERSION",
    "PROFILE", "SCHEMA_ENCODING", "bag_file", "bag_files", "bag_summary", "deserialize", "main", "message_class",
    "full_name", "message_definition", "qos_to_dicts", "qos_to_yaml", "read_bag_metadata", "read_messages", "repair",
    "repaired_path", "type_hash", "_interface_file", "_type_name_of",
]
