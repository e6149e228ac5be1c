"""SIGTERM and SIGINT during an estimate: stop cleanly, keep every finished row, say how far it got.

:func:`stop_on_signals` turns SIGTERM into :class:`Stop` (SIGINT already raises ``KeyboardInterrupt``) in
the main thread, so that the estimate can flush its finished rows, stop its workers and raise
:class:`Interrupted`, which the command line prints as one line and exits with ``128 + signal``
(130 for SIGINT, 143 for SIGTERM).  While that cleanup runs, further signals are ignored.
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager


class Stop(BaseException):
    """SIGTERM arrived (a BaseException, so that no ``except Exception`` on the way swallows it)."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


class Interrupted(Exception):
    """A command stopped by a signal: an estimate after storing ``stored`` of its ``total`` rays.

    ``text`` replaces the message of an estimate's count (a margin, sweep or scenario says what it kept).
    """

    def __init__(self, signum: int, stored: int = 0, total: int = 0, text: str | None = None):
        self.signum, self.stored, self.total = signum, stored, total
        super().__init__(text or f"interrupted: {stored} of {total} rays stored; rerun the same command to "
                                 "finish")

    @property
    def exit_code(self) -> int:
        """``128 + signal``, as a shell reports a process ended by it."""
        return 128 + self.signum


def signal_number(exc: BaseException) -> int:
    """Return the signal behind ``exc`` (a :class:`Stop` or a ``KeyboardInterrupt``)."""
    return exc.signum if isinstance(exc, Stop) else int(signal.SIGINT)


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextmanager
def stop_on_signals():
    """Within the block, SIGTERM raises :class:`Stop` in the main thread (elsewhere: nothing changes)."""
    if not _main_thread():
        yield
        return

    def handler(signum, frame):
        raise Stop(signum)

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextmanager
def signals_ignored():
    """Ignore SIGINT and SIGTERM for the duration of a short cleanup (main thread only)."""
    if not _main_thread():
        yield
        return
    previous = {s: signal.signal(s, signal.SIG_IGN) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
