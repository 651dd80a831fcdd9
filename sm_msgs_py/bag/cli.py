"""``sm-bag info`` and ``sm-bag repair``, and the summaries they print."""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Any, Iterable, Iterator, Optional

from .. import signals
from .errors import BagError
from .folder import bag_files, repaired_path
from .reader import BagReader
from .repair import repair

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
            r = BagReader(args.bag)          # a folder of several files reads as one bag
            print(json.dumps({**r.summary(), "metadata": r.metadata()}, indent=2))
            return 0
        files = bag_files(args.bag)
        out = args.output or repaired_path(args.bag)
        if Path(args.bag).is_dir():  # a bag folder: the copy is a bag folder too (files + metadata.yaml)
            if Path(out).exists() and any(Path(out).iterdir()):
                raise BagError(f"{out} already exists; remove it or choose --output")
        elif len(files) > 1:
            raise BagError(f"{args.bag} holds {len(files)} files")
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
    """See :meth:`BagReader.summary`; a folder's summary says so (``folder``), and for a folder of
    several files gives their sums (``files``: each file's own summary)."""
    out = BagReader(path).summary()
    if Path(path).is_dir():
        out["folder"] = str(path)
    return out
