"""QoS as rosbag2 writes it: the ``offered_qos_profiles`` YAML of a channel (Jazzy's string form)."""
from __future__ import annotations

from typing import Any, Iterable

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
