"""One writer per output: an advisory lock file ``<out>.lock`` beside each results file.

A second run on the same output does not wait: it fails at once with a one-line error naming the PID of
the run that holds the lock (exit code 2 on the command line), because two runs of one configuration would
only duplicate work, and a run of another configuration would replace the first one's file.  The lock is
``flock(2)`` on the lock file: the kernel releases it when its holder dies (even by ``SIGKILL``), so a stale
lock file never blocks a rerun.  Platforms without ``fcntl`` run without the lock.

The lock file is opened with ``O_NOFOLLOW``: a symbolic link (or anything but a regular file) at the lock
path is refused, never written through.  A lock file removed (or replaced) while its run holds it would let a
second run take a new one; :func:`verify_held`, called by the atomic writer before every file it renames into
place, notices it: the run takes the lock again if nobody else did, and otherwise stops with
:class:`OutputBusy` before writing anything more.
"""

from __future__ import annotations

import os
import stat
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


_HELD: dict[Path, list] = {}  # lock path -> [fd, output] of the locks this process holds
_FLAGS = os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)


def _open(path: Path, out) -> int:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, _FLAGS, 0o666)
    except OSError as exc:
        if path.is_symlink():
            raise JobError(f"lock file {path} of {out} is a symbolic link; refusing to write through it "
                           "(remove it)") from None
        raise JobError(f"output path {out} cannot be written: {exc.strerror or exc}") from None
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise JobError(f"lock file {path} of {out} is not a regular file; refusing to use it (remove it)")
    return fd


def _same_file(path: Path, fd: int) -> bool:
    try:
        st, own = os.stat(path, follow_symlinks=False), os.fstat(fd)
    except FileNotFoundError:
        return False
    return (st.st_ino, st.st_dev) == (own.st_ino, own.st_dev)


def verify_held() -> None:
    """Check that every lock this process holds is still its lock file (see the module docstring).

    A removed or replaced lock file is taken again when free; raises :class:`OutputBusy` when another run
    took it meanwhile.
    """
    if fcntl is None:
        return
    for path, entry in list(_HELD.items()):
        fd, out = entry
        if _same_file(path, fd):
            continue
        new = _open(path, out)
        try:
            fcntl.flock(new, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(new)
            os.close(new)
            raise OutputBusy(f"the lock file {path} was removed during this run and another doa run (PID "
                             f"{holder}) now writes {out}; stopping without writing it") from None
        os.ftruncate(new, 0)
        os.pwrite(new, f"{os.getpid()}\n".encode(), 0)
        os.close(fd)
        entry[0] = new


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
        fd = _open(path, out)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(fd)
            os.close(fd)
            raise OutputBusy(f"{out} is being written by another doa run (PID {holder}, lock file {path}); "
                             "wait for it to finish or choose another --out") from None
        if _same_file(path, fd):  # the holder before us may have removed it between our open and lock: retry
            break
        os.close(fd)
    entry = [fd, out]
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        _HELD[path] = entry
        yield
    finally:
        _HELD.pop(path, None)
        if _same_file(path, entry[0]):  # never remove a lock file another run has taken since
            try:
                path.unlink()
            except OSError:
                pass
        os.close(entry[0])
