"""The estimate: every (fault, controller, ray) searched in parallel with joblib, rows streamed to disk.

``estimate(config)`` is the one call behind ``doa estimate`` and ``doa run``; it returns the results as a
pandas DataFrame.  Workers return rows; this process alone writes.  Finished rays are written as atomic
part files (``<out>.parts/<config hash>/part-NNNNN.parquet``) as they arrive, so a killed run loses at most
the rays in flight; a rerun of the same configuration computes only the missing rays, then merges every
row into one Parquet file and removes the parts.  A different configuration (tolerance, rays, plant file
content, parameters) has a different hash and never mixes its rows with the old ones.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
from joblib import Parallel, delayed, parallel_config

from ._version import __version__
from .closedloop import ClosedLoop
from .controllers import check_estimable
from .errors import JobError, ResultsError
from .faultparams import apply_fault_params
from .plant import Plant, plant_label, resolve_plant
from .rays import Rays, make_rays
from .results import KEY, read_metadata, read_results, schema, to_table, write_atomic
from .worker import check_params, params_for, ray_row

CONTROLLER_CHOICES = ("fca", "standard")
# after the schema's fixed columns: the fault the controller was designed for and the detection delay
BELIEF_COLUMNS = {"believed": pa.string(), "detection_delay": pa.int64()}
# relative CPU cost of a ray per controller (mimo2x5 stuck grid:32, one process: standard 0.67 s, fca 0.26 s)
RAY_COST = {"standard": 2.6, "fca": 1.0}
PART_ROWS = 64  # rows per part file (also flushed every PART_SECONDS)
PART_SECONDS = float(os.environ.get("DOA_FLUSH_SECONDS", "2.0"))  # at most this long between part files


@dataclass(frozen=True)
class EstimateConfig:
    """Everything that determines the rows of an estimate (the configuration hash covers it).

    ``jobs``, ``out``, ``backend`` and ``scheduler`` only say where and how to run, not what.
    """

    plant: str | Plant  # a name, a path to a plant file or a Plant (doa.plant.resolve_plant)
    faults: tuple[str, ...] = ()
    controllers: tuple[str, ...] = CONTROLLER_CHOICES
    rays: str = "grid:32"
    outputs: tuple[int, int] = (0, 1)
    directions: str | None = None
    tol: float = 1e-3
    seed: int = 0
    max_steps: int = 2000
    r_cap: float = 1e6
    params: dict = field(default_factory=dict)
    fault_params: dict = field(default_factory=dict)  # doa.faultparams: stuck actuator/position, limit scale
    believed: str | None = None  # the fault the controllers are designed for (None: each true fault)
    detection_delay: int = 0  # samples of the `none` design before the believed one (doa.closedloop)
    rates: bool = False  # apply the faults' rate limits in the closed loop (eq. 9)
    jobs: int = 2
    out: str | None = None
    backend: str = "loky"
    scheduler: str | None = None

    def validate(self) -> None:
        """Check the options once, up front, with the bad value in the message."""
        if not (isinstance(self.tol, (int, float)) and math.isfinite(self.tol) and 0 < self.tol < 1):
            raise JobError(f"tol: got {self.tol!r}, expected a relative tolerance in (0, 1)")
        if not isinstance(self.max_steps, int) or self.max_steps < 1:
            raise JobError(f"max_steps: got {self.max_steps!r}, expected a positive integer")
        if not isinstance(self.jobs, int) or self.jobs < 1:
            raise JobError(f"jobs: got {self.jobs!r}, expected a positive integer")
        if not (isinstance(self.r_cap, (int, float)) and self.r_cap > 0):
            raise JobError(f"r_cap: got {self.r_cap!r}, expected a positive radius")
        for c in self.controllers:  # registered and estimable (aliases are expanded by resolve_controllers)
            check_estimable(c, "controllers")
        if self.believed is not None and not isinstance(self.believed, str):
            raise JobError(f"believed: got {self.believed!r}, expected a fault name of the plant")
        if not isinstance(self.detection_delay, int) or isinstance(self.detection_delay, bool) or \
                self.detection_delay < 0:
            raise JobError(f"detection_delay: got {self.detection_delay!r}, expected a non-negative integer "
                           "number of samples")
        if not isinstance(self.rates, bool):
            raise JobError(f"rates: got {self.rates!r}, expected true or false")
        if self.backend not in ("loky", "dask"):
            raise JobError(f"backend: got {self.backend!r}, expected one of loky, dask")
        if self.backend == "dask" and not self.scheduler:
            raise JobError("backend 'dask' needs a scheduler address (--scheduler tcp://HOST:PORT)")

    def default_out(self) -> Path:
        """Default results path under ``results/``, named after the plant's ``name`` (also given by path)."""
        rays = self.rays.replace(":", "")
        return Path("results") / f"{plant_label(self.plant)}-{'-'.join(self.faults) or 'all'}-{rays}.parquet"


@dataclass
class Prepared:
    """A validated estimate: the plant, the rays, the faults and the configuration hash."""

    config: EstimateConfig
    plant: Plant
    rays: Rays
    faults: tuple[str, ...]
    record: dict
    config_hash: str
    tasks: list[tuple[str, str, int]]


def _file_hash(path: str) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def prepare(config: EstimateConfig) -> Prepared:
    """Validate ``config``, load its plant and rays and build every controller once (bad input raises)."""
    config.validate()
    plant = apply_fault_params(resolve_plant(config.plant), config.fault_params, config.faults)
    faults = config.faults or tuple(plant.faults)
    for f in (*faults, *([config.believed] if config.believed else [])):
        plant.fault(f)
    rays = make_rays(config.rays, plant.C, config.seed, config.outputs, config.directions)
    check_params(config.controllers, config.params)
    for f in faults:  # builds controllers and certificates: a fault that cannot be realised fails here
        for c in config.controllers:
            ClosedLoop(plant, f, c, params_for(c, config.params), config.max_steps, **belief_args(config))
    record = {
        "plant": plant.name, "plant_hash": plant.content_hash, "faults": list(faults),
        "controllers": list(config.controllers), "rays": rays.spec, "outputs": list(config.outputs),
        "directions_hash": _file_hash(config.directions) if config.directions else None,
        "tol": config.tol, "seed": config.seed, "max_steps": config.max_steps, "r_cap": config.r_cap,
        "params": config.params,
        **({"fault_params": config.fault_params} if config.fault_params else {}),
        **belief_args(config, only_set=True),  # in the hash only when set: older hashes stay valid
    }
    digest = hashlib.sha256(json.dumps(record, sort_keys=True, default=str).encode()).hexdigest()[:16]
    tasks = [(f, c, i) for f in faults for c in config.controllers for i in range(len(rays.D))]
    return Prepared(config, plant, rays, faults, record, digest, tasks)


def _parts_dir(out: Path, digest: str) -> Path:
    return out.parent / f"{out.name}.parts" / digest


def stored_rows(out: Path, digest: str) -> pd.DataFrame:
    """Rows already computed for configuration ``digest``: the merged file if its hash matches, plus parts."""
    frames = []
    if out.is_file():
        try:
            if read_metadata(out).get("config_hash") == digest:
                frames.append(read_results(out))
        except ResultsError:
            pass  # a foreign or stale file is recomputed and replaced
    parts = _parts_dir(out, digest)
    if parts.is_dir():
        frames += [pq.read_table(p).to_pandas() for p in sorted(parts.glob("part-*.parquet"))]
    if not frames:
        return pd.DataFrame()
    return pd.concat(frames, ignore_index=True).drop_duplicates(KEY, keep="first")


def estimate(config: EstimateConfig, progress: Callable[[int, int], None] | None = None) -> pd.DataFrame:
    """Run (or resume) an estimate and return its rows, also written to ``config.out``.

    Parameters
    ----------
    config : EstimateConfig
    progress : callable ``(done, total)``, optional
        Called as rays finish (rays already stored count as done).

    Returns
    -------
    pandas.DataFrame
        One row per (fault, controller, ray), schema in :mod:`doa.results`; ``df.attrs`` holds the
        metadata (``config``, ``config_hash``, ``plant_hash``, ``version``, ``seed``).

    Examples
    --------
    >>> from doa import EstimateConfig, estimate
    >>> df = estimate(EstimateConfig(plant="mimo2x5", faults=("stuck",), rays="grid:8"))  # doctest: +SKIP
    """
    prep = prepare(config)
    out = Path(config.out) if config.out else config.default_out()
    check_writable(out)
    plant, rays = prep.plant, prep.rays
    sch = schema(plant.n, plant.k, BELIEF_COLUMNS)
    meta = {"version": __version__, "config": json.dumps(prep.record, sort_keys=True, default=str),
            "config_hash": prep.config_hash, "plant_hash": plant.content_hash, "seed": config.seed}
    done = stored_rows(out, prep.config_hash)
    have = set(map(tuple, done[KEY].itertuples(index=False))) if len(done) else set()
    todo = [(f, c, i) for f, c, i in prep.tasks if (plant.name, f, c, i) not in have]
    # largest first: the costly controllers' rays go out first so the cheap ones fill both cores at the end
    todo.sort(key=lambda t: -RAY_COST.get(t[1], 1.0))
    total = len(prep.tasks)
    if progress:
        progress(total - len(todo), total)
    parts = _parts_dir(out, prep.config_hash)
    buffer: list[dict] = []
    for stale in [*parts.glob(".*.tmp"), *out.parent.glob(f".{out.name}.*.tmp")]:
        stale.unlink(missing_ok=True)  # temporaries of a killed run (never renamed, never read)
    n_parts = 1 + max((int(p.stem.split("-")[1]) for p in parts.glob("part-*.parquet")), default=-1)
    last_flush = time.monotonic()

    def flush():
        nonlocal n_parts, last_flush
        if buffer:
            parts.mkdir(parents=True, exist_ok=True)
            write_atomic(to_table(pd.DataFrame(buffer), sch, meta), parts / f"part-{n_parts:05d}.parquet")
            n_parts += 1
            buffer.clear()
        last_flush = time.monotonic()

    if todo:
        out.parent.mkdir(parents=True, exist_ok=True)
        calls = (delayed(ray_row)(plant, f, c, i, rays.D[i], float(rays.theta[i]), config.params,
                                  config.tol, config.max_steps, config.r_cap, **belief_args(config))
                 for f, c, i in todo)
        with _backend(config):
            # consecutive rays share the worker's active-set cache: batches of up to 16, at least 4 per worker
            batch = max(1, min(16, len(todo) // (4 * config.jobs)))
            runner = Parallel(n_jobs=config.jobs, return_as="generator_unordered", batch_size=batch)
            finished = total - len(todo)
            for row in runner(calls):
                buffer.append(row)
                finished += 1
                if len(buffer) >= PART_ROWS or time.monotonic() - last_flush > PART_SECONDS:
                    flush()
                if progress:
                    progress(finished, total)
        flush()
    replaced = None
    if out.is_file():
        try:
            old = read_metadata(out).get("config_hash")
            replaced = old if old != prep.config_hash else None
        except ResultsError:
            replaced = "not a doa results file"
    rows = with_belief_columns(stored_rows(out, prep.config_hash), config)
    order = {f: i for i, f in enumerate(prep.faults)}, {c: i for i, c in enumerate(config.controllers)}
    rows = rows.assign(_f=rows.fault.map(order[0]), _c=rows.controller.map(order[1]))
    rows = rows.sort_values(["_f", "_c", "ray"]).drop(columns=["_f", "_c"]).reset_index(drop=True)
    write_atomic(to_table(rows, sch, meta), out)
    if parts.is_dir():
        for p in parts.glob("part-*.parquet"):
            p.unlink()
        parts.rmdir()
        if not any(parts.parent.iterdir()):
            parts.parent.rmdir()
    result = read_results(out)
    result.attrs["path"] = str(out)
    result.attrs["computed"] = len(todo)
    if replaced:
        result.attrs["replaced"] = replaced
    return result


def belief_args(config: EstimateConfig, only_set: bool = False) -> dict:
    """Return the closed loop's ``believed``, ``detection_delay``, ``rates`` (``only_set``: if set)."""
    args = {"believed": config.believed, "detection_delay": config.detection_delay, "rates": config.rates}
    if only_set:
        return {k: v for k, v in args.items() if v not in (None, 0, False)}
    return args


def with_belief_columns(rows: pd.DataFrame, config: EstimateConfig) -> pd.DataFrame:
    """``rows`` with the ``believed`` and ``detection_delay`` columns (filled in for rows stored before them).

    Stored rows share the configuration hash, so they were computed with this configuration's belief.
    """
    if not len(rows):
        return rows
    believed = rows.fault if config.believed is None else pd.Series(config.believed, index=rows.index)
    have = rows["believed"] if "believed" in rows else pd.Series(None, index=rows.index, dtype=object)
    delay = rows["detection_delay"] if "detection_delay" in rows else pd.Series(None, index=rows.index)
    return rows.assign(believed=have.fillna(believed),
                       detection_delay=delay.fillna(config.detection_delay).astype("int64"))


def check_writable(out: Path) -> None:
    """Fail before any computation when the results path cannot be written."""
    if out.is_dir():
        raise JobError(f"output path {out} is a folder, expected a .parquet file path")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        probe = out.parent / f".{out.name}.probe.tmp"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise JobError(f"output path {out} cannot be written: {exc.strerror or exc}") from None


def _backend(config: EstimateConfig):
    """joblib's local process pool, or a Dask cluster through joblib's Dask backend."""
    if config.backend == "dask":
        try:
            from distributed import Client
        except ImportError:
            raise JobError("backend 'dask' needs the distributed extra: pip install '.[distributed]'") from None
        client = Client(config.scheduler)
        return _DaskContext(client)
    return parallel_config(backend="loky")


class _DaskContext:
    """Run joblib on a Dask client for the duration of a ``with`` block, then close the client."""

    def __init__(self, client):
        self.client = client
        self.cfg = parallel_config(backend="dask")

    def __enter__(self):
        self.cfg.__enter__()
        return self

    def __exit__(self, *exc):
        self.cfg.__exit__(*exc)
        self.client.close()
        return False


def config_dict(config: EstimateConfig) -> dict:
    """A JSON-friendly view of the configuration."""
    return asdict(config)
