"""Job files (``jobs/*.toml``): reading one, the kinds registered to run it, and the path rules.

A job file holds one top-level table naming its kind (``[estimate]``, ``[sweep]``, ``[scenario]``,
``[margin]``); each kind's module registers its runner in :data:`JOB_KINDS` and ``doa run`` dispatches
on the table name.  Paths in a job file are resolved against the job file by :func:`job_path` and must
stay under its folder or the working directory.  :func:`check_sweep_size` bounds the points of a sweep
(:data:`SWEEP_LIMIT` without ``force``) before any point is built.
"""

from __future__ import annotations

import math
import os
import tomllib
from pathlib import Path
from typing import Callable

from doa.core.errors import JobError

JOB_KINDS: dict[str, Callable] = {}
KNOWN_KINDS = ("estimate", "sweep", "scenario", "margin")  # read before their modules register them
SWEEP_LIMIT = 1000  # points of a sweep without --force (each point is one estimate per controller)


def read_job(path: str | Path) -> tuple[str, dict, Path]:
    """Read a job file; return its kind, its table and its path (errors name the file and field)."""
    p = Path(path)
    if not p.is_file():
        raise JobError(f"{p}: job file not found")
    try:
        data = tomllib.loads(p.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise JobError(f"{p}: malformed TOML: {exc}") from None
    kinds = [k for k in data if isinstance(data[k], dict)]
    valid = sorted({*KNOWN_KINDS, *JOB_KINDS})
    if len(kinds) != 1 or kinds[0] not in valid:
        raise JobError(f"{p}: expected exactly one job table, one of [{'], ['.join(valid)}]; got {kinds}")
    return kinds[0], data[kinds[0]], p


def job_path(p: Path, value: str, field: str) -> str:
    """Resolve a path of job file ``p`` against it; it must stay under its folder or the working dir."""
    folder = p.resolve().parent
    target = Path(os.path.normpath(folder / Path(value).expanduser()))
    real = target.resolve()
    if not (real.is_relative_to(folder) or real.is_relative_to(Path.cwd().resolve())):
        raise JobError(f"{p}: field '{field}': got {value!r}, which resolves to {real}, outside the job "
                       f"file's folder {folder} and the working directory; give it on the command line "
                       "instead")
    cwd = Path.cwd().resolve()
    return os.path.relpath(target, cwd) if target.is_relative_to(cwd) else str(target)


def sweep_size(grid, points) -> int:
    """Count the points of a sweep table without expanding it."""
    if isinstance(grid, dict):
        return math.prod(len(v) if isinstance(v, list) else 1 for v in grid.values())
    return len(points) if isinstance(points, list) else 0


def check_sweep_size(grid, points, force: bool = False) -> None:
    """Refuse a sweep of more than :data:`SWEEP_LIMIT` points unless ``force`` (before expanding it)."""
    n = sweep_size(grid, points)
    if n > SWEEP_LIMIT and not force:
        raise JobError(f"sweep of {n} points is above the limit of {SWEEP_LIMIT}; pass --force to run it")
