"""Loss accounting shared by every node, the recorder and the launcher (no rclpy here).

DDS numbers every sample a writer sends (``publication_sequence_number`` in rclpy's message
info, 1, 2, 3, ... per publisher). A subscriber that sees 7 after 5 lost 6; one whose first
sample is 4 missed 1..3, published before it matched. rclpy (Jazzy) does not say which
publisher sent a sample, so :class:`SequenceTracker` tells publishers apart by a caller-given
stream key when it has one (the recorder uses the DiagnosticStatus name) and otherwise by their
numbers: a sample continues the stream that expects it, or the nearest one below it (a gap),
or opens a new stream (a new or restarted publisher).
"""
from __future__ import annotations

from collections import Counter
from typing import Hashable, Mapping

MAX_STREAMS = 32  # publisher streams remembered per key (a restarted publisher opens a new one)


class SequenceTracker:
    """Per topic: samples received, samples missed before the first one of each publisher, gaps."""

    def __init__(self) -> None:
        self.received: Counter[str] = Counter()
        self.gaps: Counter[str] = Counter()
        self.missed_before_first: Counter[str] = Counter()
        self._next: dict[tuple[str, Hashable], list[int]] = {}
        # per (topic, stream key) when the caller gives one: received, missed_before_first, gaps
        self.by_stream: dict[tuple[str, Hashable], Counter[str]] = {}

    def see(self, topic: str, sequence: int | None, stream: Hashable = None) -> int:
        """Account one sample; returns the number of samples this one shows lost mid-stream."""
        self.received[topic] += 1
        per = self.by_stream.setdefault((topic, stream), Counter()) if stream is not None else Counter()
        per["received"] += 1
        if sequence is None or sequence <= 0:
            return 0  # the middleware gave no number: nothing can be checked
        nexts = self._next.setdefault((topic, stream), [])
        if sequence in nexts:
            nexts[nexts.index(sequence)] = sequence + 1
            return 0
        below = [n for n in nexts if n < sequence]
        if below:
            expected = max(below)
            nexts[nexts.index(expected)] = sequence + 1
            self.gaps[topic] += sequence - expected
            per["gaps"] += sequence - expected
            return sequence - expected
        nexts.append(sequence + 1)  # a publisher we had not heard yet (or one that restarted)
        if len(nexts) > MAX_STREAMS:
            nexts.pop(0)
        self.missed_before_first[topic] += sequence - 1
        per["missed_before_first"] += sequence - 1
        return 0

    def as_dict(self) -> dict[str, dict[str, int]]:
        topics = sorted(set(self.received) | set(self.gaps) | set(self.missed_before_first))
        return {t: {"received": self.received[t], "gaps": self.gaps[t],
                    "missed_before_first": self.missed_before_first[t]} for t in topics}


# ---------------------------------------------------------------- diagnostics keys
def topic_key(prefix: str, topic: str) -> str:
    """``published`` + ``/sm/transitions`` -> ``published.sm.transitions`` (the /diagnostics key form)."""
    return prefix + topic.replace("/", ".")


def per_topic(values: Mapping[str, float], prefix: str) -> dict[str, int]:
    """Inverse of :func:`topic_key` over a node's diagnostics: ``{topic: value}`` for one prefix."""
    out = {}
    for key, value in values.items():
        if key.startswith(prefix + "."):
            out[key[len(prefix):].replace(".", "/")] = int(value)
    return out
