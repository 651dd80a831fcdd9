"""What goes wrong with a bag, as exceptions that name the file and the record.

:class:`BagError` is a ValueError (callers that caught ValueError before still do); its kinds:
:class:`BagNotFoundError` (also a FileNotFoundError: no bag there, or a file its metadata lists is
missing), :class:`BagFormatError` (not a rosbag2 MCAP bag, or a metadata.yaml that is not one) and
:class:`BagTopicError` (a topic asked for or written that the bag does not have as such).
"""
from __future__ import annotations


class BagError(ValueError):
    """A bag that cannot be read or written as asked; the message names the file (and record)."""


class BagNotFoundError(BagError, FileNotFoundError):
    """No bag at the path, or a file its metadata.yaml lists is missing."""


class BagFormatError(BagError):
    """Not a rosbag2 MCAP bag: a metadata.yaml without its mapping, a folder without .mcap files."""


class BagTopicError(BagError, KeyError):
    """A topic the bag does not have, or has under another type."""

    def __str__(self) -> str:          # KeyError would quote the message
        return str(self.args[0]) if self.args else ""
