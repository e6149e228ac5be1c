"""The one atomic writer: every file the tool writes goes through :func:`atomic_path`.

A file is written to a temporary ``.<name>.<random>.tmp`` in the folder of its destination, flushed to disk
and renamed over the destination with :func:`os.replace`, so a reader (or a run killed at any moment) sees
either the old file or the complete new one, never a half-written file.  The temporary is created with mode
``0o666`` filtered by the process umask, as :func:`open` would create the file (not ``0o600`` like
:func:`tempfile.mkstemp`).  Temporaries of a killed run match ``.<name>.*.tmp`` and are never read.

* :func:`atomic_path` — context manager yielding the temporary path, for writers that take a path
  (``pyarrow.parquet.write_table``, ``Figure.savefig``).
* :func:`write_bytes`, :func:`write_text`, :func:`save_figure` — the common cases.

A destination that exists and is not a regular file (a folder, device, FIFO or socket) is refused with
:class:`~doa.core.errors.JobError`: renaming over it would replace ``/dev/null`` or a pipe another program
reads.  Before the rename, the locks this process holds are checked (:func:`doa.core.locking.verify_held`),
so a run whose lock file was removed and taken by another run writes nothing more.
"""

from __future__ import annotations

import os
import secrets
import stat
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from doa.core.errors import JobError


def _create_temporary(path: Path) -> Path:
    """Create a new empty file ``.<name>.<random>.tmp`` beside ``path`` (mode from the umask)."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0)
    while True:
        tmp = path.parent / f".{path.name}.{secrets.token_hex(4)}.tmp"
        try:
            os.close(os.open(tmp, flags, 0o666))
        except FileExistsError:
            continue
        return tmp


def refuse_special(path: Path) -> None:
    """Raise :class:`~doa.core.errors.JobError` if ``path`` exists and is not a regular file (or a link)."""
    try:
        st = os.stat(path, follow_symlinks=False)
    except OSError:
        return
    if stat.S_ISDIR(st.st_mode):
        raise JobError(f"{path}: is a folder, expected a file path")
    if not (stat.S_ISREG(st.st_mode) or stat.S_ISLNK(st.st_mode)):
        raise JobError(f"{path}: is not a regular file (a device, FIFO or socket); refusing to replace it")


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on a clean exit it replaces ``path`` atomically.

    The folder of ``path`` is created if missing.  If the body raises (or the writer leaves no file),
    the temporary is removed and ``path`` is left as it was.

    Examples
    --------
    >>> import pyarrow as pa, pyarrow.parquet as pq
    >>> with atomic_path("results/t.parquet") as tmp:  # doctest: +SKIP
    ...     pq.write_table(pa.table({"a": [1]}), tmp)
    """
    from doa.core.locking import verify_held

    path = Path(path)
    refuse_special(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _create_temporary(path)
    try:
        yield tmp
        _fsync(tmp)
        verify_held()
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; returns the path."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_text(path: str | Path, text: str, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically (UTF-8 by default); returns the path."""
    return write_bytes(path, text.encode(encoding))


def save_figure(fig, path: str | Path, **savefig_kw) -> Path:
    """``fig.savefig`` to ``path`` atomically, the format taken from the file's suffix; returns the path."""
    path = Path(path)
    savefig_kw.setdefault("format", path.suffix.lstrip(".") or None)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, **savefig_kw)
    return path
