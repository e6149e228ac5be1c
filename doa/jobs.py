"""Job files (``jobs/*.toml``): data describing a batch run, executed with ``doa run JOB``.

A job file holds one top-level table naming its kind.  ``[estimate]`` keys mirror ``doa estimate``::

    [estimate]
    plant = "mimo2x5"
    faults = ["none", "tighter", "stuck"]     # default: every fault of the plant
    controllers = ["fca", "standard"]         # estimable names; "all": every one, "both": these two
    rays = "grid:64"                          # or "sphere:K"; or directions = "file.npy"
    outputs = [0, 1]
    tol = 1e-3
    seed = 0
    max_steps = 2000
    r_cap = 1e6
    jobs = 2
    out = "results/figs10-12.parquet"         # relative paths are relative to the working directory
    figures = "results/figs10-12"             # optional: write the figures there (default: none)
    backend = "loky"                          # or "dask" with scheduler = "tcp://HOST:PORT"
    believed = "none"                         # optional: the fault the controllers are designed for
    detection_delay = 0                       # optional: samples of the none design first
    rates = false                             # optional: apply the rate limits (eq. 9)

Other kinds register themselves in :data:`JOB_KINDS`.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Callable

from .batch import CONTROLLER_CHOICES, EstimateConfig
from .controllers import resolve_controllers
from .errors import JobError

ESTIMATE_KEYS = {"plant", "faults", "controllers", "rays", "outputs", "directions", "tol", "seed",
                 "max_steps", "r_cap", "params", "jobs", "out", "figures", "backend", "scheduler",
                 "believed", "detection_delay", "rates"}

JOB_KINDS: dict[str, Callable] = {}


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
    valid = sorted({"estimate", *JOB_KINDS})
    if len(kinds) != 1 or kinds[0] not in valid:
        raise JobError(f"{p}: expected exactly one job table, one of [{'], ['.join(valid)}]; got {kinds}")
    return kinds[0], data[kinds[0]], p


def _typed(p: Path, table: dict, key: str, kind, what: str, default):
    if key not in table:
        return default
    v = table[key]
    if not isinstance(v, kind) or isinstance(v, bool) and kind is not bool:
        raise JobError(f"{p}: field 'estimate.{key}': got {v!r}, expected {what}")
    return v


def estimate_config(table: dict, p: Path, **overrides) -> tuple[EstimateConfig, str | None]:
    """Build the :class:`EstimateConfig` of an ``[estimate]`` table (plus its figures folder)."""
    unknown = sorted(set(table) - ESTIMATE_KEYS)
    if unknown:
        raise JobError(f"{p}: unknown field(s) {unknown} in [estimate]; valid: {', '.join(sorted(ESTIMATE_KEYS))}")
    if "plant" not in table:
        raise JobError(f"{p}: missing required field 'estimate.plant'")
    outputs = _typed(p, table, "outputs", list, "two output indices", [0, 1])
    if len(outputs) != 2 or not all(isinstance(i, int) for i in outputs):
        raise JobError(f"{p}: field 'estimate.outputs': got {outputs!r}, expected two output indices")
    kw = dict(
        plant=_typed(p, table, "plant", str, "a plant name", None),
        faults=tuple(_typed(p, table, "faults", list, "a list of fault names", [])),
        controllers=resolve_controllers(
            _typed(p, table, "controllers", list, "a list of controller names", list(CONTROLLER_CHOICES)),
            f"{p}: field 'estimate.controllers'"),
        rays=_typed(p, table, "rays", str, "a ray spec grid:K or sphere:K", "grid:32"),
        outputs=tuple(outputs),
        directions=_typed(p, table, "directions", str, "a path", None),
        tol=_typed(p, table, "tol", (int, float), "a relative tolerance in (0, 1)", 1e-3),
        seed=_typed(p, table, "seed", int, "an integer seed", 0),
        max_steps=_typed(p, table, "max_steps", int, "a positive integer", 2000),
        r_cap=_typed(p, table, "r_cap", (int, float), "a positive radius", 1e6),
        params=_typed(p, table, "params", dict, "a table of controller parameters", {}),
        jobs=_typed(p, table, "jobs", int, "a positive integer", 2),
        out=_typed(p, table, "out", str, "a path", None),
        backend=_typed(p, table, "backend", str, "loky or dask", "loky"),
        scheduler=_typed(p, table, "scheduler", str, "a scheduler address", None),
        believed=_typed(p, table, "believed", str, "a fault name of the plant", None),
        detection_delay=_typed(p, table, "detection_delay", int, "a non-negative number of samples", 0),
        rates=_typed(p, table, "rates", bool, "true or false", False),
    )
    kw.update({k: v for k, v in overrides.items() if v is not None})
    cfg = EstimateConfig(**kw)
    cfg.validate()
    return cfg, _typed(p, table, "figures", str, "a folder path", None)
