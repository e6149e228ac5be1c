"""The declared results schema and Parquet I/O (pyarrow).

One row per (plant, fault, controller, ray).  Columns, in order:

=============  ========  =====================================================================
column         type      meaning
=============  ========  =====================================================================
plant          string    plant name
fault          string    fault scenario name
controller     string    controller name (``fca``, ``standard``, ...)
ray            int32     ray index within the job's ray set
theta          float64   angle in the output plane (grid rays), NaN otherwise
r_lo           float64   largest radius seen to converge (0 if none)
r_hi           float64   smallest radius seen not to converge (diverged, bounded, undecided), or r_ncr, or inf
r_ncr          float64   null-controllable-region bound along the ray (inf: mode not excited)
status         string    ok | capped | undecided | not_star_shaped | solver_failed
n_sims         int32     closed-loop simulations run for this ray
n_steps        int64     MPC steps (QP solves) over those simulations
n_bisect       int32     bisection iterations
wall_s         float64   wall time of the ray search, seconds
r_undecided    float64   smallest radius whose run stayed undecided (unclassified), NaN otherwise
r_bounded      float64   smallest radius whose run was a bounded non-converging orbit, NaN otherwise
d_0..d_{n-1}   float64   unit direction
x_0..x_{n-1}   float64   boundary point r_lo d
y_0..y_{k-1}   float64   its output projection C x
yncr_0..       float64   output projection of the NCR bound point r_ncr C d (NaN when r_ncr = inf)
<param>        any       swept parameter values (sweep jobs), after the fixed columns
=============  ========  =====================================================================

Key-value metadata: ``doa.schema`` (schema version), ``doa.version``, ``doa.config`` (JSON of the job
configuration), ``doa.config_hash``, ``doa.plant_hash`` (SHA-256 of the plant file), ``doa.seed``.
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from .atomic import atomic_path
from .errors import ResultsError

SCHEMA_VERSION = "1"
KEY = ["plant", "fault", "controller", "ray"]
TIMING = ["wall_s"]
_FIXED = [
    ("plant", pa.string()), ("fault", pa.string()), ("controller", pa.string()), ("ray", pa.int32()),
    ("theta", pa.float64()), ("r_lo", pa.float64()), ("r_hi", pa.float64()), ("r_ncr", pa.float64()),
    ("status", pa.string()), ("n_sims", pa.int32()), ("n_steps", pa.int64()), ("n_bisect", pa.int32()),
    ("wall_s", pa.float64()), ("r_undecided", pa.float64()), ("r_bounded", pa.float64()),
]


def schema(n: int, k: int, extra: dict[str, pa.DataType] | None = None) -> pa.Schema:
    """Results schema for a plant with ``n`` states and ``k`` outputs (plus swept-parameter columns)."""
    fields = list(_FIXED)
    fields += [(f"d_{i}", pa.float64()) for i in range(n)]
    fields += [(f"x_{i}", pa.float64()) for i in range(n)]
    fields += [(f"y_{i}", pa.float64()) for i in range(k)]
    fields += [(f"yncr_{i}", pa.float64()) for i in range(k)]
    fields += list((extra or {}).items())
    return pa.schema(fields)


def to_table(df: pd.DataFrame, sch: pa.Schema, metadata: dict[str, str]) -> pa.Table:
    """Check ``df`` against ``sch`` (same columns, castable types) and attach the metadata."""
    missing = [f for f in sch.names if f not in df.columns]
    extra = [c for c in df.columns if c not in sch.names]
    if missing or extra:
        raise ResultsError(f"rows do not match the results schema (missing {missing}, unexpected {extra})")
    table = pa.Table.from_pandas(df[sch.names], schema=sch, preserve_index=False)
    meta = {b"doa.schema": SCHEMA_VERSION.encode()}
    meta.update({f"doa.{k}".encode(): str(v).encode() for k, v in metadata.items()})
    return table.replace_schema_metadata(meta)


def write_atomic(table: pa.Table, path: str | Path) -> Path:
    """Write ``table`` to ``path`` through the atomic writer (:func:`doa.atomic.atomic_path`)."""
    path = Path(path)
    try:
        with atomic_path(path) as tmp:
            pq.write_table(table, tmp)
    except OSError as exc:
        raise ResultsError(f"{path}: cannot write results: {exc.strerror or exc}") from None
    return path


def read_metadata(path: str | Path) -> dict[str, str]:
    """The ``doa.*`` key-value metadata of a results file (raises if it is not this tool's Parquet)."""
    path = Path(path)
    if not path.is_file():
        raise ResultsError(f"{path}: results file not found")
    try:
        meta = pq.read_schema(path).metadata or {}
    except (pa.ArrowInvalid, OSError) as exc:
        raise ResultsError(f"{path}: not a Parquet file ({exc})") from None
    out = {k.decode()[4:]: v.decode() for k, v in meta.items() if k.startswith(b"doa.")}
    if out.get("schema") != SCHEMA_VERSION:
        raise ResultsError(f"{path}: not a doa results file (metadata 'doa.schema' is "
                           f"{out.get('schema')!r}, expected {SCHEMA_VERSION!r})")
    return out


def read_results(path: str | Path) -> pd.DataFrame:
    """Read a results file written by this tool; ``df.attrs`` holds its metadata (config parsed)."""
    meta = read_metadata(path)
    df = pq.read_table(path).to_pandas()
    missing = [name for name, _ in _FIXED if name not in df.columns]
    if missing:
        raise ResultsError(f"{path}: results file lacks the columns {missing}")
    df.attrs.update(meta)
    if "config" in meta:
        df.attrs["config"] = json.loads(meta["config"])
    return df
