"""SIGINT and SIGTERM as a request to stop that the process's own loop checks; never an exception.

Why: Python runs a signal handler wherever the main thread is, including inside rclpy's C++
message conversion. An exception raised there (``KeyboardInterrupt`` from the default handler or
from a handler that raises) comes out of pybind11 as ``RuntimeError: Unable to convert call
argument '0' to Python object`` and ends the process with a traceback instead of an orderly stop
(the known rclpy Ctrl-C pitfall). The handlers here only count; every loop of the project looks
at :attr:`StopRequest.requested` instead.

Escalation, the same in every process:

* first signal: the orderly stop (the loop ends, ``close()`` runs, counters are acknowledged);
* second signal: the stop hurries (waits for drains and acknowledgements are cut short;
  files are still closed, so a bag is still indexed);
* ``kill_after``-th signal (default 3): the process ends at once by that signal's default action
  (no traceback; the exit status names the signal).

A parent starts its children with these signals *blocked* (:func:`spawn_blocked`): a signal sent
while the child is still importing stays pending instead of ending it with a traceback, and is
delivered the moment the child installs its handlers (:meth:`StopRequest.install`).
"""
from __future__ import annotations

import contextlib
import os
import signal
from typing import Callable, Iterator

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
_current: "StopRequest | None" = None


class Interrupted(Exception):
    """Raised by :func:`raise_if_requested` at a point the program chose (never from a handler):
    a long loop of plain Python (reading a bag) ends there and the caller reports the stop."""


class StopRequest:
    """Counts SIGINT/SIGTERM; the process's loops look at it. The handler does nothing else than
    count and call ``on_signal`` hooks, which must not raise and must not take locks the main
    thread may hold (``threading.Event.set`` can deadlock there: the flag is a plain int)."""

    def __init__(self, kill_after: int | None = 3) -> None:
        self.count = 0
        self.signum: int | None = None
        self.kill_after = kill_after
        self.hooks: list[Callable[[int], None]] = []
        self._previous: dict[int, object] = {}

    @property
    def requested(self) -> bool:
        """A stop was asked for (one signal or more)."""
        return self.count > 0

    @property
    def hurried(self) -> bool:
        """A second signal came during the stop: cut waits short."""
        return self.count > 1

    def request(self, signum: int = signal.SIGINT) -> None:
        """What a signal does; also callable by the program itself (a stop asked for in code)."""
        self._handle(signum, None)

    def _handle(self, signum: int, _frame: object) -> None:
        self.count += 1
        if self.signum is None:
            self.signum = signum
        if self.kill_after is not None and self.count >= self.kill_after:
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)
            return
        for hook in list(self.hooks):
            try:
                hook(self.count)
            except Exception:  # noqa: BLE001 - a hook must never turn a signal into an exception
                pass

    def install(self) -> "StopRequest":
        """Install the counting handlers for SIGINT and SIGTERM (main thread only), then unblock
        both, so that a signal held pending since the process started (:func:`spawn_blocked`)
        arrives now, as a request."""
        global _current
        for s in STOP_SIGNALS:
            self._previous.setdefault(s, signal.signal(s, self._handle))
        _current = self
        signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)
        return self

    def restore(self) -> None:
        """Put back the handlers that were there before :meth:`install` (in-process callers)."""
        global _current
        for s, handler in self._previous.items():
            signal.signal(s, handler)
        self._previous.clear()
        if _current is self:
            _current = None


def requested() -> bool:
    """A stop was requested of this process (False when no :class:`StopRequest` is installed)."""
    return _current is not None and _current.requested


def raise_if_requested() -> None:
    """:class:`Interrupted` if a stop was requested: for long loops of the program's own code."""
    if requested():
        raise Interrupted(f"stopped by {signal.Signals(_current.signum).name}")


def install(kill_after: int | None = 3) -> StopRequest:
    """The process's :class:`StopRequest`, installed: the first statement of every entry point.
    Called again, it returns the one already installed (signals counted so far are kept)."""
    if _current is not None:
        _current.kill_after = kill_after
        return _current
    return StopRequest(kill_after).install()


@contextlib.contextmanager
def spawn_blocked() -> Iterator[None]:
    """Block SIGINT/SIGTERM in this thread while a child is started: the child inherits the mask
    across exec, so a stop sent while it imports stays pending until its :meth:`StopRequest.install`.
    Signals sent to this process meanwhile stay pending too and arrive when the block ends."""
    old = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)
