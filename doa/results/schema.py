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
status         string    ok | capped | undecided | not_star_shaped | solver_failed | orbit_heuristic |
                         ok_simulated | no_equilibrium | no_certificate (see doa.core.outcomes)
n_sims         int32     closed-loop simulations run for this ray
n_steps        int64     MPC steps (QP solves) over those simulations
n_bisect       int32     radii run to bracket the boundary (the first probe and bisection; not the star check)
wall_s         float64   wall time of the ray search, seconds
r_undecided    float64   smallest radius whose run stayed undecided (unclassified), NaN otherwise
r_bounded      float64   smallest radius whose run was a bounded non-converging orbit, NaN otherwise
decided_by     string    what decided each end of the bracket, ``<lower>/<upper>`` (docs/theory.md §7)
d_0..d_{n-1}   float64   unit direction
x_0..x_{n-1}   float64   boundary point r_lo d
y_0..y_{k-1}   float64   its output projection C x
yncr_0..       float64   output projection of the NCR bound point r_ncr C d (NaN when r_ncr = inf)
refine_round   int32     refined estimates (``--refine``) only, last: the round that added the ray (0: base)
<param>        any       swept parameter values (sweep jobs), after the fixed columns
=============  ========  =====================================================================

Key-value metadata: ``doa.schema`` (schema version), ``doa.kind`` (``estimate`` or ``sweep``),
``doa.version``, ``doa.estimator.config`` (JSON of the job configuration), ``doa.config_hash``,
``doa.plant_hash`` (SHA-256 of the plant file), ``doa.seed``, ``doa.names`` (JSON: the plant's ``states``,
``outputs`` and ``actuators``), ``doa.units`` and ``doa.output_matrix`` (C, JSON), ``doa.rows_digest``
(:func:`rows_digest`: SHA-256 of the column names, types and every value, so that a file rewritten with its
metadata kept, rows changed, is found on read) and ``doa.digest`` (of the metadata itself).  The same, with
the JSON values parsed, is stored under ``PANDAS_ATTRS``, so that a plain ``pandas.read_parquet`` fills
``df.attrs``. ``theta`` carries ``unit: rad`` in its field metadata, ``wall_s`` ``unit: s``.

Files are written with Parquet page checksums (CRC-32) and read with their verification; every row is
checked for consistency on read (:mod:`doa.results.verify`), so a corrupted file is an error naming it, never
a silently wrong number.  :func:`with_names` renames the indexed columns after the plant's names.
"""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from doa.core.atomic import atomic_path
from doa.core.errors import CorruptResults, ResultsError
from doa.results.verify import FIXED, check_rows, expected_columns

SCHEMA_VERSION = "1"
KEY = ["plant", "fault", "controller", "ray"]
TIMING = ["wall_s"]
_FIXED = [
    ("plant", pa.string()), ("fault", pa.string()), ("controller", pa.string()), ("ray", pa.int32()),
    ("theta", pa.float64()), ("r_lo", pa.float64()), ("r_hi", pa.float64()), ("r_ncr", pa.float64()),
    ("status", pa.string()), ("n_sims", pa.int32()), ("n_steps", pa.int64()), ("n_bisect", pa.int32()),
    ("wall_s", pa.float64()), ("r_undecided", pa.float64()), ("r_bounded", pa.float64()),
    ("decided_by", pa.string()),
]
assert tuple(n for n, _ in _FIXED) == FIXED
FIELD_META = {"theta": {"unit": "rad", "description": "angle in the output plane (grid rays), NaN otherwise"},
              "wall_s": {"unit": "s", "description": "wall time of the ray search"}}
JSON_KEYS = ("config", "names", "units", "output_matrix", "sweep_params", "infeasible", "ncr_volume")


def schema(n: int, k: int, extra: dict[str, pa.DataType] | None = None) -> pa.Schema:
    """Results schema for a plant with ``n`` states and ``k`` outputs (plus swept-parameter columns)."""
    fields = list(_FIXED)
    fields += [(f"d_{i}", pa.float64()) for i in range(n)]
    fields += [(f"x_{i}", pa.float64()) for i in range(n)]
    fields += [(f"y_{i}", pa.float64()) for i in range(k)]
    fields += [(f"yncr_{i}", pa.float64()) for i in range(k)]
    fields += list((extra or {}).items())
    return pa.schema([pa.field(name, typ, metadata=FIELD_META.get(name)) for name, typ in fields])


def plant_metadata(plant) -> dict[str, str]:
    """Return the metadata a results file carries about its plant: names, units, the output matrix C."""
    names = {"states": list(plant.state_names), "outputs": list(plant.output_names),
             "actuators": list(plant.actuator_names)}
    units = {"theta": "rad", "wall_s": "s", "sampling_time": "s"}
    for what in ("states", "outputs", "actuators"):
        u = getattr(plant, f"{what[:-1]}_units", None)
        if u:
            units[what] = list(u)
    return {"names": json.dumps(names), "units": json.dumps(units),
            "output_matrix": json.dumps(np.asarray(plant.C, float).tolist())}


def attrs_from_metadata(meta: dict[str, str]) -> dict:
    """``df.attrs`` of a results file: its ``doa.*`` metadata with the JSON values parsed."""
    attrs = dict(meta)
    for key in JSON_KEYS:
        if isinstance(attrs.get(key), str):
            try:
                attrs[key] = json.loads(attrs[key])
            except ValueError:
                raise ResultsError(f"metadata 'doa.{key}' is not valid JSON") from None
    return attrs


def to_table(df: pd.DataFrame, sch: pa.Schema, metadata: dict[str, str]) -> pa.Table:
    """Check ``df`` against ``sch`` (same columns, castable types) and attach the metadata."""
    missing = [f for f in sch.names if f not in df.columns]
    extra = [c for c in df.columns if c not in sch.names]
    if missing or extra:
        raise ResultsError(f"rows do not match the results schema (missing {missing}, unexpected {extra})")
    table = pa.Table.from_pandas(df[sch.names], schema=sch, preserve_index=False)
    doa = {"schema": SCHEMA_VERSION, **{k: str(v) for k, v in metadata.items()}}
    doa.pop("digest", None)
    doa["rows_digest"] = rows_digest(table)
    pandas_attrs = json.dumps(attrs_from_metadata(doa), default=str)
    doa["digest"] = _digest(doa, pandas_attrs)
    meta = {f"doa.{k}".encode(): v.encode() for k, v in doa.items()}
    meta[b"PANDAS_ATTRS"] = pandas_attrs.encode()
    return table.replace_schema_metadata(meta)


def rows_digest(table: pa.Table) -> str:
    """SHA-256 (16 hex digits) of a table's content: column names and types, null masks and every value.

    Numbers are hashed as their float64 or int64 bytes, everything else (strings, lists, booleans) as the JSON
    of its Python values, so the digest is the same for the table written and the table read back.
    """
    h = hashlib.sha256()
    types = [re.sub(r"<(item|element): ", "<", str(f.type)) for f in table.schema]  # list child: a name only
    h.update(json.dumps([[f.name, t] for f, t in zip(table.schema, types, strict=True)],
                                separators=(",", ":")).encode())
    h.update(str(table.num_rows).encode())
    for col in table.columns:
        col = col.combine_chunks() if isinstance(col, pa.ChunkedArray) else col
        h.update(np.asarray(col.is_null(), dtype=bool).tobytes())
        typ = col.type
        if pa.types.is_floating(typ) or pa.types.is_integer(typ):
            want = np.float64 if pa.types.is_floating(typ) else np.int64
            values = col.fill_null(0).to_numpy(zero_copy_only=False)
            h.update(np.ascontiguousarray(values, dtype=want).tobytes())
        else:
            h.update(json.dumps(col.to_pylist(), default=str, separators=(",", ":")).encode())
    return h.hexdigest()[:16]


def check_rows_digest(path, table: pa.Table, meta: dict[str, str]) -> None:
    """Raise :class:`~doa.core.errors.CorruptResults` when ``table`` does not match ``doa.rows_digest``."""
    want = meta.get("rows_digest")
    if want is not None and rows_digest(table) != want:  # files written before the digest have none
        raise CorruptResults(f"{path}: its rows were changed after it was written (the content digest in its "
                             "metadata does not match; a file rewritten with its metadata kept)")


def _digest(doa: dict[str, str], pandas_attrs: str) -> str:
    """SHA-256 (16 hex digits) of the metadata, so that a corrupted key or value is found on read."""
    text = json.dumps([sorted((k, v) for k, v in doa.items() if k != "digest"), pandas_attrs])
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def write_atomic(table: pa.Table, path: str | Path) -> Path:
    """Write ``table`` to ``path`` through the atomic writer (:func:`doa.core.atomic.atomic_path`).

    Pages carry CRC-32 checksums (verified on read); the file gets the umask's permissions.
    """
    path = Path(path)
    try:
        with atomic_path(path) as tmp:
            pq.write_table(table, tmp, write_page_checksum=True)
    except OSError as exc:
        raise ResultsError(f"{path}: cannot write results: {exc.strerror or exc}") from None
    return path


def _reason(exc: BaseException) -> str:
    """Return the first line of a reader's error, shortened (the file's own bytes are never quoted)."""
    text = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
    return re.sub(r"'[^']*'", "'...'", text)[:120]


def read_table_checked(path: str | Path, meta: dict[str, str]) -> pa.Table:
    """Read the table of ``path`` with its page checksums and content digest verified (errors name it).

    ``meta`` is the file's ``doa.*`` metadata (:func:`read_metadata`, or a kind's own reader).
    """
    try:
        table = pq.read_table(path, page_checksum_verification=True)
    except (pa.ArrowException, OSError, ValueError, TypeError, KeyError, IndexError, MemoryError) as exc:
        raise CorruptResults(f"{path}: unreadable results file ({_reason(exc)})") from None
    check_rows_digest(path, table, meta)
    return table


def read_metadata(path: str | Path) -> dict[str, str]:
    """Return the ``doa.*`` metadata of a results file (raises if it is not this tool's Parquet)."""
    path = Path(path)
    if not path.is_file():
        raise ResultsError(f"{path}: results file not found")
    try:
        meta = pq.read_schema(path).metadata or {}
        out = {k.decode()[4:]: v.decode() for k, v in meta.items() if k.startswith(b"doa.")}
        pandas_attrs = meta.get(b"PANDAS_ATTRS", b"").decode()
    except (pa.ArrowException, OSError, UnicodeDecodeError) as exc:
        raise ResultsError(f"{path}: not a Parquet file ({_reason(exc)})") from None
    if out.get("schema") != SCHEMA_VERSION:
        got = out.get("schema")
        got = got if got is None or re.fullmatch(r"\w{1,8}", got) else "unreadable"
        raise ResultsError(f"{path}: not a doa results file (metadata 'doa.schema' is "
                           f"{got!r}, expected {SCHEMA_VERSION!r})")
    if "digest" in out and out["digest"] != _digest(out, pandas_attrs):  # files of earlier versions have none
        raise CorruptResults(f"{path}: corrupted metadata (its digest does not match)")
    if "config" in out and "config_hash" in out and \
            hashlib.sha256(out["config"].encode()).hexdigest()[:16] != out["config_hash"]:
        raise CorruptResults(f"{path}: corrupted metadata (doa.estimator.config does not match "
                             "doa.config_hash)")
    return out


def file_kind(meta: dict[str, str]) -> str:
    """``estimate`` or ``sweep`` (files written before ``doa.kind`` existed: from their keys)."""
    return meta.get("kind") or ("sweep" if "sweep_params" in meta else "estimate")


def read_verified(path: str | Path, complete: bool = True) -> tuple[pd.DataFrame, dict]:
    """Rows and attrs of a results file, page checksums and every row verified (errors name the file).

    ``complete``: a final estimate file must hold every (fault, controller, ray) of its configuration.
    """
    path = Path(path)
    meta = read_metadata(path)
    try:
        return _verified(path, meta, complete)
    except CorruptResults:
        raise
    except ResultsError as exc:
        raise CorruptResults(f"{path}: {str(exc).removeprefix(f'{path}: ')}") from None


def _verified(path: Path, meta: dict, complete: bool) -> tuple[pd.DataFrame, dict]:
    try:
        attrs = attrs_from_metadata(meta)
        table = pq.read_table(path, page_checksum_verification=True)
        df = table.to_pandas(ignore_metadata=True)
    except ResultsError:
        raise
    except (pa.ArrowException, OSError, ValueError, TypeError, KeyError, IndexError, MemoryError) as exc:
        raise ResultsError(f"unreadable results file ({_reason(exc)})") from None
    extra = attrs.get("sweep_params") if file_kind(meta) == "sweep" else None
    if extra is not None and not (isinstance(extra, list) and all(isinstance(e, str) for e in extra)):
        raise ResultsError("metadata 'doa.sweep_params' is not a list of names")
    cfg = attrs.get("config") if isinstance(attrs.get("config"), dict) else {}
    refined = file_kind(meta) == "estimate" and bool(cfg.get("refine"))  # refined grid rays (--refine)
    n, k, fixed = expected_columns(list(df.columns), ["refine_round"] if refined else extra)
    want, got = schema(n, k, {"believed": pa.string(), "detection_delay": pa.int64(),
                              "refine_round": pa.int32()}), table.schema
    new = "digest" in meta  # files of earlier versions carry no field metadata
    if not all(got.field(f.name).equals(f, check_metadata=new) for f in want if f.name in got.names):
        raise ResultsError("column types differ from the results schema")
    if "r_bounded" not in df:  # a file written before the column existed
        df.insert(len(fixed), "r_bounded", np.nan)
        fixed = [*fixed, "r_bounded"]
    if "decided_by" not in df:  # ... before decided_by: unknown
        df.insert(len(fixed), "decided_by", "")
    C = attrs.get("output_matrix")
    try:
        C = np.asarray(C, float) if C is not None else None
        if C is not None and C.shape != (k, n):
            raise ValueError
    except (ValueError, TypeError):
        raise ResultsError(f"metadata 'doa.output_matrix' is not a {k}x{n} matrix") from None
    tol, r_cap = cfg.get("tol"), cfg.get("r_cap")
    check_rows(df, str(path), n, k, tol=tol if isinstance(tol, float) else None,
               r_cap=r_cap if isinstance(r_cap, (int, float)) else None, C=C)
    _check_keys(df, path, meta, cfg, extra, complete)
    check_rows_digest(path, table, meta)  # last: a rule a row breaks is named first, the digest the rest
    return df, attrs


def _check_keys(df: pd.DataFrame, path: Path, meta: dict, cfg: dict, extra, complete: bool) -> None:
    """Every key once; a final estimate file holds every (fault, controller, ray) of its configuration."""
    key = KEY + list(extra or [])
    if df.duplicated(key).any():
        raise ResultsError(f"{path}: {int(df.duplicated(key).sum())} rows repeat a (fault, controller, ray)")
    if not complete or meta.get("part") or file_kind(meta) != "estimate":
        return
    m = re.fullmatch(r"(?:grid|sphere):(\d+)", str(cfg.get("rays", "")))
    faults, ctls = cfg.get("faults"), cfg.get("controllers")
    if m and isinstance(faults, list) and isinstance(ctls, list):
        K = int(m[1])
        extra_rays = cfg.get("refine") if isinstance(cfg.get("refine"), int) else 0  # doa.estimator.refine
        rays = df.ray.nunique() if extra_rays and set(range(K)) <= set(df.ray) else K
        want = len(faults) * len(ctls) * rays
        inside = df.fault.isin(faults) & df.controller.isin(ctls) & df.ray.between(0, K + extra_rays - 1)
        if extra_rays and not ((df.refine_round == 0) == (df.ray < K)).all():
            raise ResultsError(f"{path}: a refine_round is 0 for a refined ray or not 0 for a base ray")
        if len(df) != want or not inside.all():
            raise ResultsError(f"{path}: holds {int(inside.sum())} of the {want} rows of its configuration "
                               "(a short or mixed file; rerun the estimate to complete it)")


def read_results(path: str | Path) -> pd.DataFrame:
    """Read a results file written by this tool; ``df.attrs`` holds its metadata (JSON values parsed)."""
    df, attrs = read_verified(path)
    df.attrs.update(attrs)
    return df


def with_names(df: pd.DataFrame, names: dict | None = None) -> pd.DataFrame:
    """``df`` with ``x_i``/``d_i`` named after the plant's states and ``y_i``/``yncr_i`` after its outputs.

    ``x_0 -> x_<state 0>``, ``d_0 -> d_<state 0>``, ``y_0 -> y_<output 0>``, ``yncr_0 -> yncr_<output 0>``
    and ``u_i -> u_<actuator i>`` (the prefix stays: a state and an output may share a name, as ADMIRE's
    ``p``).  ``names`` defaults to ``df.attrs["names"]`` (``states``, ``outputs``, ``actuators`` lists).

    Examples
    --------
    >>> df = with_names(pd.read_parquet("results/mimo2x5-stuck-grid32.parquet"))  # doctest: +SKIP
    >>> df[["controller", "y_y1", "y_y2"]]  # doctest: +SKIP
    """
    names = names if names is not None else df.attrs.get("names")
    if isinstance(names, str):
        names = json.loads(names)
    if not isinstance(names, dict):
        raise ResultsError("with_names: the frame has no attrs['names'] (read it with pandas.read_parquet or "
                           "doa.results.schema.read_results from a results file), and no names were given")
    mapping = {}
    for prefix, what in (("x_", "states"), ("d_", "states"), ("y_", "outputs"), ("yncr_", "outputs"),
                         ("u_", "actuators")):
        labels = list(names.get(what) or [])
        for i, label in enumerate(labels):
            if f"{prefix}{i}" in df.columns:
                mapping[f"{prefix}{i}"] = f"{prefix}{label}"
    clash = sorted({v for v in mapping.values() if v in df.columns and v not in mapping})
    if clash or len(set(mapping.values())) != len(mapping):
        raise ResultsError("with_names: the plant's names give repeated columns "
                           f"{clash or 'among themselves'}")
    return df.rename(columns=mapping)
