"""The output discipline: what every command that writes a file asks before (and while) it writes.

Every command (``estimate``, ``run`` of every job kind, ``sweep``, ``margin``, ``scenario``, ``simulate``,
``plot``, ``report``) claims its output through :func:`claim`, which applies the same rules everywhere:

* **the path** (:func:`out_path`): no null byte, not empty; a symbolic link is followed to the file it names,
  so a link and its target share one lock and one file (the link itself is kept);
* **what may be replaced** (:func:`check_destination`): a folder, device, FIFO or socket never (the atomic
  writer refuses them too, :mod:`doa.core.atomic`); a regular file only when it is a doa results file of the
  same kind (its Parquet metadata ``doa.kind``), otherwise only with ``--force``;
* **one writer** (:mod:`doa.core.locking`): the lock file ``<out>.lock``, never through a symbolic link; a
  lock file removed while its run holds it is noticed before the next write
  (:func:`doa.core.locking.verify_held`);
* **signals** (:mod:`doa.core.signals`): inside :func:`claim`, SIGTERM raises :class:`~doa.core.signals.Stop`
  so that the command stops its workers and ends with one line and ``128 + signal``;
* **environment settings** (:func:`env_number`): validated like options, a bad value is a one-line error.

Sizes are bounded where they are read: sweep points (:func:`doa.core.jobfiles.check_sweep_size`), rays
(``EstimateConfig``), simulation steps (:data:`MAX_STEPS`) and nesting of plant and job files
(:data:`MAX_NESTING`).
"""

from __future__ import annotations

import math
import os
import stat
from contextlib import contextmanager
from pathlib import Path

from doa.core.errors import DoaError, JobError

MAX_STEPS = 1_000_000  # samples of one simulation without --force (its record is held in memory)
MAX_NESTING = 64  # arrays and tables nested deeper than this in a plant or job file are refused

# what a kind's files carry as metadata ``doa.kind`` (estimate files written before the key: ``doa.schema`` 1)
RESULT_KINDS = ("estimate", "sweep", "simulation", "margin", "scenario")


class OutputRefused(JobError):
    """An output path that must not (or cannot) be written."""


def out_path(value, what: str = "--out") -> Path:
    """Return output path ``value`` checked (no null byte, not empty), a symbolic link followed."""
    if isinstance(value, os.PathLike):
        value = os.fspath(value)
    if not isinstance(value, str):
        raise OutputRefused(f"{what}: got {type(value).__name__} {value!r}, expected a file path")
    if not value or "\0" in value:
        raise OutputRefused(f"{what}: got {value!r}, expected a file path (not empty, no null byte)")
    path = Path(value)
    if path.is_symlink():
        path = Path(os.path.relpath(os.path.realpath(path))) if not path.is_absolute() else \
            Path(os.path.realpath(path))
    return path


def stored_kind(path: Path) -> str | None:
    """Return the doa kind of results file ``path`` (``estimate``, ``sweep``, ...); None: not one of ours."""
    try:
        import pyarrow.parquet as pq

        meta = pq.read_schema(path).metadata or {}
    except Exception:  # noqa: BLE001  (anything unreadable as Parquet is "not one of ours")
        return None
    kind = meta.get(b"doa.kind")
    if kind is not None:
        return kind.decode("utf-8", "replace")
    if meta.get(b"doa.scenario") is not None:  # scenario records written before doa.kind
        return "scenario"
    if meta.get(b"doa.schema") == b"1":  # estimate and sweep files written before doa.kind
        return "sweep" if b"doa.sweep_params" in meta else "estimate"
    return None


def check_destination(out: Path, kind: str, force: bool = False, what: str = "--out") -> bool:
    """Refuse ``out`` unless it is absent or a doa ``kind`` file (any regular file with ``force``).

    A folder, device, FIFO or socket is refused whatever ``force``.  Returns whether ``out`` holds a file
    of this kind already.  The folder must be writable (probed with an empty temporary).
    """
    same = False
    if _refuse_special(out, what):
        have = stored_kind(out)
        same = have == kind
        if not same and not force:
            why = f"a doa {have} results file, not a {kind} one" if have else f"not a doa {kind} results file"
            raise OutputRefused(f"refusing to replace {out}: {why}; pass --force to replace it, or choose "
                                f"another {what}")
    probe_folder(out, what)
    return same


def _refuse_special(out: Path, what: str) -> bool:
    """Refuse a folder, device, FIFO or socket at ``out``; return whether a regular file is there."""
    try:
        st = os.stat(out)
    except FileNotFoundError:
        return False
    except OSError as exc:
        raise OutputRefused(f"{what} {out}: cannot be written: {exc.strerror or exc}") from None
    if stat.S_ISDIR(st.st_mode):
        raise OutputRefused(f"{what} {out}: is a folder, expected a file path")
    if not stat.S_ISREG(st.st_mode):
        raise OutputRefused(f"{what} {out}: is not a regular file (a device, FIFO or socket); refusing to "
                            "replace it")
    return True


def probe_folder(out: Path, what: str = "--out") -> None:
    """Create the folder of ``out`` if missing and check that a file can be created in it."""
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        probe = out.parent / f".{out.name}.probe.tmp"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise OutputRefused(f"{what} {out}: cannot be written: {exc.strerror or exc}") from None


def check_figure(path: Path) -> None:
    """Refuse a figure path that is a folder, device, FIFO or socket (figures replace figures freely)."""
    try:
        st = os.stat(path)
    except OSError:
        return
    if not stat.S_ISREG(st.st_mode):
        raise OutputRefused(f"{path}: is not a regular file; refusing to write a figure over it")


@contextmanager
def claim(out, kind: str, force: bool = False, what: str = "--out", signals: bool = True):
    """Hold output ``out`` of ``kind`` for the block: path rules, replace rules, the lock, signals.

    Yields the path to write (a symbolic link resolved).  Raises :class:`OutputRefused` or
    :class:`~doa.core.locking.OutputBusy` before anything is computed.
    """
    from doa.core.locking import output_lock
    from doa.core.signals import stop_on_signals

    path = out_path(out, what)
    _refuse_special(path, what)  # before the lock: no <out>.lock beside a device (/dev/null.lock)
    with output_lock(path):
        check_destination(path, kind, force, what)
        if signals:
            with stop_on_signals():
                yield path
        else:
            yield path


def env_number(name: str, default: float, minimum: float = 0.0, integer: bool = False) -> float:
    """Return environment setting ``name`` as a number ``>= minimum`` (unset or empty: ``default``).

    A value that is not such a number is a :class:`~doa.core.errors.DoaError` naming the variable, as a bad
    option is.
    """
    text = os.environ.get(name, "").strip()
    if not text:
        return default
    try:
        value = int(text) if integer else float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value >= minimum):
        kind = "an integer" if integer else "a finite number"
        raise DoaError(f"environment variable {name}: got {text!r}, expected {kind} >= {minimum:g}")
    return value


def check_nesting(data, where: str, limit: int = MAX_NESTING) -> None:
    """Refuse TOML data (tables and arrays) nested deeper than ``limit`` (iteratively: no recursion limit)."""
    stack = [(data, 1)]
    while stack:
        value, depth = stack.pop()
        if depth > limit:
            raise DoaError(f"{where}: nested deeper than {limit} levels (arrays or tables); refusing to read "
                           "it")
        if isinstance(value, dict):
            stack += [(v, depth + 1) for v in value.values()]
        elif isinstance(value, list):
            stack += [(v, depth + 1) for v in value]
