"""One writer per output: an advisory lock file ``<out>.lock`` beside each results file.

A second run on the same output does not wait: it fails at once with a one-line error naming the PID of
the run that holds the lock (exit code 2 on the command line), because two runs of one configuration would
only duplicate work, and a run of another configuration would replace the first one's file.  The lock is
``flock(2)`` on the lock file: the kernel releases it when its holder dies (even by ``SIGKILL``), so a stale
lock file never blocks a rerun.  Platforms without ``fcntl`` run without the lock.
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path

from doa.core.errors import JobError

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None


class OutputBusy(JobError):
    """Another process holds the lock of this output."""


def lock_path(out: str | Path) -> Path:
    """Return the lock file of results path ``out``."""
    out = Path(out)
    return out.parent / f"{out.name}.lock"


def _holder(fd: int) -> str:
    try:
        text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
    except OSError:
        return "unknown"
    return text if text.isdigit() else "unknown"


@contextmanager
def output_lock(out: str | Path):
    """Hold the lock of ``out`` for the duration of the block (raises :class:`OutputBusy` if taken)."""
    if fcntl is None:
        yield
        return
    path = lock_path(out)
    while True:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError as exc:
            raise JobError(f"output path {out} cannot be written: {exc.strerror or exc}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(fd)
            os.close(fd)
            raise OutputBusy(f"{out} is being written by another doa run (PID {holder}, lock file {path}); "
                             "wait for it to finish or choose another --out") from None
        try:  # the holder before us may have removed the file between our open and our lock: retry
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        try:
            path.unlink()
        except OSError:
            pass
        os.close(fd)
