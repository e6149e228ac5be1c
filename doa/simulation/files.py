"""Simulation files: the record of one closed-loop run (``doa simulate``) as Parquet with its metadata.

The in-memory record of :func:`doa.simulation.runs.simulate` numbers its signals from 0 (``u_0``, ...), as the
scenario code indexes them.  The file numbers every indexed signal from 1, as plant files number actuators
(``stuck = [{actuator = 2, ...}]`` is the column ``u_2``).  Columns, in order:

==================  ========  ================================================================
column              type      meaning
==================  ========  ================================================================
t                   int64     sample index (0 at the start)
time_s              float64   time, seconds (``t * Ts``)
x_1..x_n            float64   state at the sample
y_1..y_k            float64   output ``C x``
vd_1..vd_d          float64   virtual control the controller asked for (``v_d``)
v_1..v_d            float64   virtual control produced, ``B u`` (effectiveness at the state)
ucmd_1..ucmd_m      float64   actuator command before clipping
u_1..u_m            float64   actuator positions applied (clipped, stuck actuators held)
lo_1..lo_m          float64   lower actuator limit at the sample (rate limits included)
hi_1..hi_m          float64   upper actuator limit at the sample
w_1..w_k            float64   output reference (only when the run had one)
status              string    status of the controller's solve at the sample (``solved``, ...)
solve_us            float64   wall time of the controller's step, microseconds
==================  ========  ================================================================

Key-value metadata (``doa.<key>``; JSON for lists and mappings): ``kind`` (``simulation``), ``schema``,
``version``, ``plant``, ``plant_hash``, ``fault`` (the true condition at t = 0), ``controller``,
``params``, ``believed`` (the fault the controller was designed for; empty: the true one),
``detection_delay`` (samples), ``x0``, ``steps`` (asked
for), ``samples`` (recorded: a run stops early on a failed solve or a blow-up), ``final_status``,
``x_final``, ``Ts``, ``enforce_rates``, ``events``, ``state_names``, ``output_names``,
``actuator_names``, ``units`` (file column to unit), ``rows_digest`` (SHA-256 of the rows,
:func:`doa.results.schema.rows_digest`) and ``digest`` (of the metadata).  The same mapping is stored under
``PANDAS_ATTRS``, so a plain ``pandas.read_parquet`` fills ``df.attrs`` too.

Reading a file verifies its page checksums, both digests and its columns against the declared schema, so a
flipped bit or a rewritten file is an error naming the file, never a changed trajectory.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from doa._version import __version__
from doa.core.errors import CorruptResults, DoaError, ResultsError
from doa.results.schema import read_table_checked, rows_digest, write_atomic

KIND = "simulation"
SCHEMA_VERSION = "simulation-1"
# indexed column families of the record and the plant dimension that counts them
FAMILIES = (("x", "n"), ("y", "k"), ("vd", "d"), ("v", "d"), ("ucmd", "m"), ("u", "m"), ("lo", "m"),
            ("hi", "m"))
INDEXED = {fam for fam, _ in FAMILIES} | {"w"}
# families named after the plant's states, outputs or actuators by :func:`named_columns`
NAME_SOURCES = {"x": "state_names", "y": "output_names", "ucmd": "actuator_names", "u": "actuator_names",
                "lo": "actuator_names", "hi": "actuator_names", "w": "output_names"}
_JSON_KEYS = ("params", "detection_delay", "x0", "steps", "samples", "x_final", "Ts", "enforce_rates",
              "events", "state_names", "output_names", "actuator_names", "units")
_UNIT_SOURCES = {"x": "state_units", "y": "output_units", "w": "output_units", "vd": "virtual_units",
                 "v": "virtual_units", "ucmd": "actuator_units",
                 "u": "actuator_units", "lo": "actuator_units", "hi": "actuator_units"}


def simulation_schema(n: int, k: int, d: int, m: int, reference: bool = False) -> pa.Schema:
    """Return the declared schema of a simulation file.

    ``n`` states, ``k`` outputs, ``d`` virtual controls, ``m`` actuators; ``reference``: with ``w_*``.
    """
    sizes = {"n": n, "k": k, "d": d, "m": m}
    fields = [("t", pa.int64()), ("time_s", pa.float64())]
    for fam, dim in FAMILIES:
        fields += [(f"{fam}_{i + 1}", pa.float64()) for i in range(sizes[dim])]
    if reference:
        fields += [(f"w_{i + 1}", pa.float64()) for i in range(k)]
    fields += [("status", pa.string()), ("solve_us", pa.float64())]
    return pa.schema(fields)


def file_column_names(record: pd.DataFrame) -> dict[str, str]:
    """Map the 0-based columns of an in-memory record (``u_0``) to the 1-based names of the file (``u_1``)."""
    out = {}
    for col in record.columns:
        fam, _, idx = str(col).rpartition("_")
        if fam in INDEXED and idx.isdigit():
            out[col] = f"{fam}_{int(idx) + 1}"
    return out


def _plant_units(plant) -> dict[str, str]:
    """Units per file column: time and solve time always; signals when the plant declares them.

    A plant declares units as optional tuples ``state_units``, ``output_units``, ``actuator_units``; a
    signal without one carries no unit entry.
    """
    units = {"time_s": "s", "solve_us": "us"}
    d = getattr(plant, "d", 0)  # virtual controls (a stand-in plant may not declare them)
    sizes = {"x": plant.n, "y": plant.k, "w": plant.k, "vd": d, "v": d, "ucmd": plant.m,
             "u": plant.m, "lo": plant.m, "hi": plant.m}
    for fam, attr in _UNIT_SOURCES.items():
        declared = tuple(getattr(plant, attr, ()) or ())
        for i in range(min(sizes[fam], len(declared))):
            if declared[i]:
                units[f"{fam}_{i + 1}"] = str(declared[i])
    return units


def simulation_metadata(spec, record: pd.DataFrame) -> dict:
    """Return the metadata of the run ``spec`` (a ``SimulationSpec``) that gave ``record``."""
    plant = spec.plant
    return {
        "kind": KIND, "schema": SCHEMA_VERSION, "version": __version__,
        "plant": plant.name, "plant_hash": plant.content_hash, "fault": spec.fault,
        "controller": spec.controller, "params": dict(spec.params),
        "believed": spec.believed or "", "detection_delay": int(spec.detection_delay),
        "x0": np.asarray(spec.x0, dtype=float).tolist(), "steps": int(spec.steps), "samples": len(record),
        "final_status": str(record.attrs.get("final_status", "")),
        "x_final": [float(v) for v in record.attrs.get("x_final", [])],
        "Ts": float(plant.Ts), "enforce_rates": bool(spec.enforce_rates),
        "events": [{key: val for key, val in asdict(ev).items() if val is not None} for ev in spec.events],
        "state_names": list(plant.state_names), "output_names": list(plant.output_names),
        "actuator_names": list(plant.actuator_names), "units": _plant_units(plant),
    }


def _json(value) -> str:
    """JSON text of ``value``; numpy arrays and scalars (controller parameters) become lists and numbers."""
    return json.dumps(value, default=lambda v: np.asarray(v).tolist())


def simulation_table(record: pd.DataFrame, spec) -> pa.Table:
    """Return the record as a table of the declared schema, 1-based columns, metadata attached."""
    plant = spec.plant
    df = record.rename(columns=file_column_names(record))
    ref = spec.reference is not None
    if ref:
        w = np.asarray(spec.reference, dtype=float)[df.t.to_numpy()]
        for i in range(plant.k):
            df[f"w_{i + 1}"] = w[:, i]
    sch = simulation_schema(plant.n, plant.k, plant.d, plant.m, reference=ref)
    missing = [c for c in sch.names if c not in df.columns]
    extra = [c for c in df.columns if c not in sch.names]
    if missing or extra:
        raise ResultsError(f"record does not match the simulation schema (missing {missing}, "
                           f"unexpected {extra})")
    table = pa.Table.from_pandas(df[sch.names], schema=sch, preserve_index=False)
    meta = simulation_metadata(spec, record)
    meta["rows_digest"] = rows_digest(table)
    text = {key: (_json(val) if key in _JSON_KEYS else str(val)) for key, val in meta.items()}
    attrs = _json(meta)
    text["digest"] = _meta_digest(text, attrs)
    kv = {f"doa.{key}".encode(): val.encode() for key, val in text.items()}
    kv[b"PANDAS_ATTRS"] = attrs.encode()
    return table.replace_schema_metadata(kv)


def _meta_digest(text: dict[str, str], attrs: str) -> str:
    """SHA-256 (16 hex digits) of the ``doa.*`` metadata and ``PANDAS_ATTRS``, the digest itself left out."""
    body = json.dumps([sorted((k, v) for k, v in text.items() if k != "digest"), attrs])
    return hashlib.sha256(body.encode()).hexdigest()[:16]


def write_simulation(record: pd.DataFrame, spec, path: str | Path) -> Path:
    """Write ``record`` (from :func:`doa.simulation.runs.simulate` of ``spec``) to ``path`` atomically."""
    return write_atomic(simulation_table(record, spec), path)


def _raw_metadata(path: Path) -> dict[bytes, bytes]:
    if not path.is_file():
        raise ResultsError(f"{path}: simulation file not found")
    try:
        return pq.read_schema(path).metadata or {}
    except (pa.ArrowException, OSError, ValueError, TypeError, IndexError, MemoryError) as exc:
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:120]
        raise ResultsError(f"{path}: not a Parquet file ({first})") from None


def is_simulation_file(path: str | Path) -> bool:
    """Return True when ``path`` is a Parquet file whose metadata says ``doa.kind = simulation``."""
    return _raw_metadata(Path(path)).get(b"doa.kind") == KIND.encode()


def read_simulation_metadata(path: str | Path) -> dict:
    """Return the metadata of a simulation file, JSON values parsed (raises if it is not one)."""
    path = Path(path)
    raw = _raw_metadata(path)
    try:
        meta = {k.decode()[4:]: v.decode() for k, v in raw.items() if k.startswith(b"doa.")}
        attrs = raw.get(b"PANDAS_ATTRS", b"").decode()
    except UnicodeDecodeError:
        raise CorruptResults(f"{path}: corrupted simulation file (metadata is not text)") from None
    if meta.get("kind") != KIND or meta.get("schema") != SCHEMA_VERSION:
        kind = meta.get("kind") if str(meta.get("kind")).isidentifier() else "unreadable"
        raise ResultsError(f"{path}: not a doa simulation file (metadata 'doa.kind' is {kind!r}; expected "
                           f"{KIND!r}, schema {SCHEMA_VERSION!r}; write it with doa simulate)")
    if "digest" in meta and meta["digest"] != _meta_digest(meta, attrs):  # earlier files have no digest
        raise CorruptResults(f"{path}: corrupted simulation file (its metadata digest does not match)")
    try:
        for key in _JSON_KEYS:
            if key in meta:
                meta[key] = json.loads(meta[key])
    except ValueError:
        raise CorruptResults(f"{path}: corrupted simulation file (metadata 'doa.{key}' is not "
                             "JSON)") from None
    return meta


def read_simulation(path: str | Path) -> pd.DataFrame:
    """Read a simulation file: the 1-based columns of the file, ``df.attrs`` the parsed metadata."""
    meta = read_simulation_metadata(path)
    table = read_table_checked(path, meta)
    names = meta.get("state_names"), meta.get("output_names"), meta.get("actuator_names")
    try:
        n, k, m = (len(v) for v in names)
        d = sum(1 for c in table.column_names if c.startswith("vd_"))
        want = simulation_schema(n, k, d, m, reference="w_1" in table.column_names)
    except TypeError:
        raise CorruptResults(f"{path}: corrupted simulation file (names missing from its metadata)") from None
    if not table.schema.remove_metadata().equals(want):
        raise CorruptResults(f"{path}: corrupted simulation file (columns differ from the simulation schema)")
    df = table.to_pandas()
    df.attrs = {**meta, "path": str(path)}
    return df


def named_columns(df: pd.DataFrame) -> pd.DataFrame:
    """Rename a simulation file's indexed columns after the plant's names: ``u_2`` → ``u_thruster_y``.

    States, outputs (and the reference ``w``) and actuators take the names stored in ``df.attrs``
    (``state_names``, ``output_names``, ``actuator_names``); virtual controls keep their numbers.
    Returns a new DataFrame; raises when two columns would get one name.
    """
    renames = {}
    for col in df.columns:
        fam, _, idx = str(col).rpartition("_")
        names = df.attrs.get(NAME_SOURCES.get(fam, ""), None)
        if names and idx.isdigit() and 1 <= int(idx) <= len(names):
            renames[col] = f"{fam}_{names[int(idx) - 1]}"
    new = [renames.get(c, c) for c in df.columns]
    dup = sorted({c for c in new if new.count(c) > 1})
    if dup:
        raise ResultsError(f"named columns: the plant's names give duplicate columns {dup}; "
                           "expected distinct state, output and actuator names")
    out = df.rename(columns=renames)
    out.attrs = dict(df.attrs)
    return out


def record_columns(df: pd.DataFrame) -> pd.DataFrame:
    """Rename a simulation file's 1-based columns back to the record's 0-based ones (``u_1`` → ``u_0``).

    The result has the columns :func:`doa.simulation.runs.simulate` returns, e.g. for
    :func:`doa.simulation.runs.cost_js`.
    """
    renames = {}
    for col in df.columns:
        fam, _, idx = str(col).rpartition("_")
        if fam in INDEXED and idx.isdigit():
            renames[col] = f"{fam}_{int(idx) - 1}"
    out = df.rename(columns=renames)
    out.attrs = dict(df.attrs)
    return out


def floats(text: str, what: str) -> np.ndarray:
    """Comma-separated finite numbers of option ``what`` (one-line error otherwise)."""
    try:
        vals = np.array([float(s) for s in text.split(",")])
    except ValueError:
        raise DoaError(f"{what}: got {text!r}, expected comma-separated numbers") from None
    if not np.all(np.isfinite(vals)):
        raise DoaError(f"{what}: got {text!r}, expected finite numbers")
    return vals


def simulate_to_file(plant: str, fault: str | None, controller: str, x0: str | None, y0: str | None,
                     steps: int, target: str | None, out: Path,
                     figure: bool = True, force: bool = False) -> tuple[str, list[Path]]:
    """``doa simulate``: run one closed loop, write its file (and figure); return a summary and the paths.

    ``x0`` (n comma-separated values) or ``y0`` (k values, ``x0 = C⁺ y0``; default 0.1 on each output).
    The output is claimed first (:func:`doa.core.outputs.claim`: lock, no device or FIFO, a file that is not
    a simulation file only with ``force``); more than :data:`~doa.core.outputs.MAX_STEPS` steps need
    ``force`` too (the record is held in memory).
    """
    from doa.core.outputs import MAX_STEPS, claim

    if steps > MAX_STEPS and not force:
        raise DoaError(f"--steps: got {steps}, above the limit of {MAX_STEPS} samples (the record is held in "
                       "memory, ~0.3 kB per sample); pass --force to run it")
    with claim(out, KIND, force) as path:
        return _simulate_to_file(plant, fault, controller, x0, y0, steps, target, path, figure)


def _simulate_to_file(plant, fault, controller, x0, y0, steps, target, out: Path, figure: bool):
    from doa.plant.model import load_plant
    from doa.simulation.runs import SimulationSpec, cost_js, simulate

    p = load_plant(plant)
    fault = fault or next(iter(p.faults))
    p.fault(fault)
    if x0 is not None:
        x = floats(x0, "--x0")
        if x.size != p.n:
            raise DoaError(f"--x0: got {x.size} values, expected {p.n} (the states of {p.name})")
    else:
        y = floats(y0, "--y0") if y0 is not None else np.full(p.k, 0.1)
        if y.size != p.k:
            raise DoaError(f"--y0: got {y.size} values, expected {p.k} (the outputs of {p.name})")
        x = np.linalg.pinv(p.C) @ y
    spec = SimulationSpec(p, controller, fault, x, steps, params={"target": target} if target else {})
    rec = simulate(spec)
    write_simulation(rec, spec, out)
    xf = np.array(rec[[f"x_{i}" for i in range(p.n)]].iloc[-1])
    summary = (f"{p.name} / {fault} / {controller}: {len(rec)} samples, status {rec.status.iloc[-1]}, "
               f"|x(T)| = {np.linalg.norm(xf):.3e}, J_s = {cost_js(rec, p):.6g}, "
               f"solve median {rec.solve_us.median():.0f} us")
    written = [Path(out)]
    if figure:
        from doa.simulation.figures import write_simulation_figures

        figs = write_simulation_figures(read_simulation(out), Path(out).parent, stem=Path(out).stem)
        written += [q for q in figs if q.suffix == ".png"]
    return summary, written
