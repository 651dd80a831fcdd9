"""The one exception type of the wire contract."""
from __future__ import annotations

from typing import Any


def _short(value: Any, limit: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


class ContractError(ValueError):
    """A message that breaks the wire contract; names the offending field and its value.

    Decoders raise it instead of truncating, padding or guessing, so a subscriber can
    reject and count the message and keep serving good ones.
    """

    def __init__(self, field: str, value: Any, reason: str) -> None:
        self.field = field
        self.value = value
        self.reason = reason
        super().__init__(f"{field}={_short(value)}: {reason}")
