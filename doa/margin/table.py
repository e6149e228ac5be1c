"""The declared schema of margin results and their Parquet I/O (atomic writes with metadata, like estimates).

=================  ========  ===========================================================================
column             type      meaning
=================  ========  ===========================================================================
margin             string    the scan's name
scalar             string    x0_scale, stuck_position, limit_scale, event_time, ref_period, ref_radius
unit               string    unit of threshold, lo, hi and point (``× x0``, ``deg``, ``s``, ``m``, ...)
decided_by         string    ``certified`` (the estimator's certificates, an ``ok`` ray), ``uncertified
                             (<status>)`` (an estimate whose ray is not ``ok``), ``simulated`` (scenario
                             classification) or ``certified+simulated`` (the fallback decided some values)
plant              string    plant name
condition          string    the fixed condition (fault and parameters) or the scenario segments judged
method             string    controller (fixed fault) or the scenario's method key
controller         string    controller name
seek               string    ``largest`` (holds below the threshold) or ``smallest`` (holds above)
direction          string    ``x0`` or ``<rays>#<i>`` for an x0 scale; null otherwise
threshold          float64   the holding end of the bracket (NaN when nothing holds)
lo, hi             float64   the bracket of the change of verdict (±inf: open at a range end)
point              float64   the paper's point (the value the report used)
verdict_point      string    the verdict at the point (converged/diverged/undecided or stable/bounded/...)
verdict_half       string    ... at point/2 (clipped to the range)
verdict_double     string    ... at 2 point (clipped to the range)
verdict_fail       string    the verdict at the failing end of the bracket (why it fails: diverged,
                             unstable, infeasible, no_certificate, ...); null when not probed
fragile            bool      the verdict at the point flips within a factor 2 (null when point = 0)
status             string    ok, beyond_range, fails_everywhere, not_estimable, infeasible, or the
                             estimator's ray status (capped, undecided, not_star_shaped, solver_failed)
note               string    why a row was not decided (the estimator's refusal), else null
n_evals            int32     values probed (estimator simulations for an x0 scale)
n_undecided        int32     probes without a decisive verdict (undecided, infeasible, no certificate)
wall_s             float64   wall time of the row
d                  list      the unit direction of an x0 scale (state space), null otherwise
=================  ========  ===========================================================================

Key-value metadata: ``doa.schema``, ``doa.kind = margin``, ``doa.version``, ``doa.estimator.config`` (JSON of
the ``[margin]`` table), ``doa.plant_hash`` (of the job's plant, when it has one).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa

from doa.core.errors import ResultsError
from doa.results.schema import read_metadata, read_table_checked, to_table, write_atomic

_S, _F = pa.string(), pa.float64()
MARGIN_SCHEMA = pa.schema([
    ("margin", _S), ("scalar", _S), ("unit", _S), ("decided_by", _S), ("plant", _S), ("condition", _S),
    ("method", _S), ("controller", _S), ("seek", _S), ("direction", _S), ("threshold", _F), ("lo", _F),
    ("hi", _F), ("point", _F), ("verdict_point", _S), ("verdict_half", _S), ("verdict_double", _S),
    ("verdict_fail", _S),
    ("fragile", pa.bool_()), ("status", _S), ("note", _S), ("n_evals", pa.int32()),
    ("n_undecided", pa.int32()), ("wall_s", _F), ("d", pa.list_(_F)),
])


def row_template(scan, plant: str, condition: str, method: str, controller: str, seek: str) -> dict:
    """Return a row with every column, the undecided ones empty."""
    return {"margin": scan.name, "scalar": scan.scalar, "unit": scan.unit, "decided_by": None, "plant": plant,
            "condition": condition, "method": method, "controller": controller, "seek": seek,
            "direction": None,
            "threshold": np.nan, "lo": np.nan, "hi": np.nan, "point": scan.point, "verdict_point": None,
            "verdict_half": None, "verdict_double": None,
            "verdict_fail": None, "fragile": None, "status": None, "note": None,
            "n_evals": 0, "n_undecided": 0, "wall_s": 0.0, "d": None}


def margin_frame(rows: list[dict], job, out: str | Path) -> pd.DataFrame:
    """Write ``rows`` to ``out`` (atomic, declared schema) and return them as read back."""
    from doa._version import __version__

    df = pd.DataFrame(rows, columns=MARGIN_SCHEMA.names)
    df["fragile"] = df["fragile"].astype("boolean")
    meta = {"kind": "margin", "version": __version__, "config": json.dumps(job.raw, sort_keys=True)}
    if job.plant is not None:
        meta["plant_hash"] = job.plant.content_hash
    write_atomic(to_table(df, MARGIN_SCHEMA, meta), out)
    result = read_margins(out)
    result.attrs["path"] = str(out)
    return result


def read_margins(path: str | Path) -> pd.DataFrame:
    """Read a margin results file (``df.attrs`` holds its metadata, ``config`` parsed)."""
    meta = read_metadata(path)
    if meta.get("kind") != "margin":
        raise ResultsError(f"{path}: not a margin results file (metadata 'doa.kind' is {meta.get('kind')!r}, "
                           "expected 'margin')")
    df = read_table_checked(path, meta).to_pandas()
    df.attrs.update(meta)
    try:
        df.attrs["config"] = json.loads(meta["config"])
    except (KeyError, ValueError):
        raise ResultsError(f"{path}: corrupted margin results file (metadata 'doa.config' "
                           "unreadable)") from None
    if list(df.columns) != MARGIN_SCHEMA.names:
        raise ResultsError(f"{path}: corrupted margin results file (columns differ from the margin schema)")
    return df
