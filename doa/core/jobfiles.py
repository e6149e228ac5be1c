"""Job files (``jobs/*.toml``): reading one, the kinds registered to run it, and the path rules.

A job file holds one top-level table naming its kind (``[estimate]``, ``[sweep]``, ``[scenario]``,
``[margin]``); each kind's module registers its runner in :data:`JOB_KINDS` and ``doa run`` dispatches
on the table name.  Paths in a job file are resolved against the job file by :func:`job_path` and must
stay under its folder or the working directory; a null byte in one is refused.

The jobs shipped with the tool are package data ``doa.jobs`` (the repository's top-level ``jobs/``), found
with :mod:`importlib.resources`, so a wheel runs them as the clone does: ``doa jobs`` lists them and
``doa run NAME`` (or ``jobs/NAME.toml`` where no such file exists) runs one.  A shipped job's *outputs*
(``out``, ``figures``) resolve as if the job file were ``jobs/NAME.toml`` of the working folder, so its
``../results/...`` lands in ``results/`` of the working folder wherever the package is installed; its
*inputs* (a scenario job, a plant file) resolve against the shipped folder.

:func:`check_sweep_size` bounds the points of a sweep
(:data:`SWEEP_LIMIT` without ``force``) before any point is built.
"""

from __future__ import annotations

import math
import os
import tomllib
from importlib import resources
from pathlib import Path
from typing import Callable

from doa.core.errors import JobError

JOB_KINDS: dict[str, Callable] = {}
KNOWN_KINDS = ("estimate", "sweep", "scenario", "margin")  # read before their modules register them
SWEEP_LIMIT = 1000  # points of a sweep without --force (each point is one estimate per controller)


JOBS_PACKAGE = "doa.jobs"


def jobs_folder() -> Path:
    """Return the folder of the shipped job files (package data ``doa.jobs``).

    A source tree used without installing it (or an editable install made before ``doa.jobs`` existed)
    has no such package: its top-level ``jobs/`` folder is the same files.
    """
    try:
        return Path(str(resources.files(JOBS_PACKAGE)))
    except ModuleNotFoundError:
        return Path(__file__).resolve().parents[2] / "jobs"


def shipped_jobs() -> list[Path]:
    """Return the shipped job files, sorted by name."""
    return sorted(jobs_folder().glob("*.toml"))


def shipped_job(name: str) -> Path:
    """Return the shipped job file ``name`` (``figs10-12``, ``figs10-12.toml`` or ``jobs/figs10-12.toml``)."""
    stem = Path(name).name.removesuffix(".toml")
    p = jobs_folder() / f"{stem}.toml"
    if not p.is_file():
        valid = ", ".join(q.stem for q in shipped_jobs())
        raise JobError(f"{name}: job file not found (and no shipped job {stem!r}; shipped: {valid})")
    return p


def is_shipped(p: Path) -> bool:
    """Whether job file ``p`` is one of the shipped jobs (package data)."""
    try:
        return p.resolve().parent == jobs_folder().resolve()
    except OSError:
        return False


def find_job(path: str | Path) -> Path:
    """Return job file ``path``; a name, or ``jobs/NAME.toml`` that does not exist here, is a shipped job."""
    text = os.fspath(path)
    if "\0" in text:
        raise JobError(f"{text!r}: a job file path has no null byte")
    p = Path(text)
    if p.is_file():
        return p
    if p.suffix in ("", ".toml") and (p.parent in (Path("."), Path("jobs"))):
        return shipped_job(text)
    raise JobError(f"{p}: job file not found")


def read_job(path: str | Path) -> tuple[str, dict, Path]:
    """Read a job file; return its kind, its table and its path (errors name the file and field)."""
    from doa.core.outputs import check_nesting

    p = find_job(path)
    try:
        data = tomllib.loads(p.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise JobError(f"{p}: malformed TOML: {exc}") from None
    except RecursionError:
        raise JobError(f"{p}: nested too deeply to read (arrays or tables hundreds deep)") from None
    check_nesting(data, str(p))
    kinds = [k for k in data if isinstance(data[k], dict)]
    valid = sorted({*KNOWN_KINDS, *JOB_KINDS})
    if len(kinds) != 1 or kinds[0] not in valid:
        raise JobError(f"{p}: expected exactly one job table, one of [{'], ['.join(valid)}]; got {kinds}")
    return kinds[0], data[kinds[0]], p


def job_path(p: Path, value: str, field: str, output: bool = False) -> str:
    """Resolve a path of job file ``p`` against it; it must stay under its folder or the working dir.

    ``output``: the path is written (``out``, ``figures``); for a shipped job it resolves against ``jobs/``
    of the working folder (see the module docstring).
    """
    if not isinstance(value, str) or not value or "\0" in value:
        raise JobError(f"{p}: field '{field}': got {value!r}, expected a path (not empty, no null byte)")
    folder = (Path.cwd() / "jobs").resolve() if output and is_shipped(p) else p.resolve().parent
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
