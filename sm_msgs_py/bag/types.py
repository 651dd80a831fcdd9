"""Message types as rosbag2 stores them: the full ``ros2msg`` definition of a type (byte for byte
what rosbag2 writes), its type hash, its Python class, and CDR back to a message."""
from __future__ import annotations

import json
import os
import re
import sys
from functools import lru_cache
from importlib import import_module
from pathlib import Path
from typing import Any

SEPARATOR = "=" * 80

MAX_DEPTH = 50

# Field types of a .msg: the first word of a line, with an optional array suffix. Same rule as
# rosbag2_cpp's LocalMessageDefinitionSource (comments start with '#' and never match).


_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")


_PRIMITIVES = frozenset({"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
                         "int32", "uint32", "int64", "uint64", "string"})


def _split(type_name: str) -> tuple[str, str, str]:
    parts = type_name.strip().split("/")
    if len(parts) == 2:
        return parts[0], "msg", parts[1]
    if len(parts) == 3:
        return parts[0], parts[1], parts[2]
    raise ValueError(f"type name {type_name!r}: expected pkg/msg/Type or pkg/Type")


def full_name(type_name: str) -> str:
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
    full = full_name(type_name)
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

    from ..errors import ContractError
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
