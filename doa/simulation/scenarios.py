"""Scenario jobs (``[scenario]`` job files): the paper's Examples 1 and 2, their tables and figures.

A scenario is one closed-loop experiment run for several methods (controller + parameters + fault), with
a fault/reset schedule and an optional output reference.  Layout of a job file::

    [scenario]
    name = "example1-admire"
    plant = "admire"
    x0 = [...]            # or x0_deg (converted to radians)
    duration_s = 75.0
    enforce_rates = false # clip to the rate limits of eq. 9 in the plant (default true)
    out = "results/example1-admire.parquet"
    events = [{t_s = 25.0, kind = "fault", fault = "tighter"}, {t_s = 30.0, kind = "reset"},
              {t_s = 50.0, kind = "stick", actuator = 2}]          # actuator 1-based
    reference = {kind = "circle", radius = 0.1, period_s = 20.0}   # or kind = "zero" (default)
    region = {method = "dfca-eq33", from_sample = 20, to_sample = 24, figure = "9"}   # optional
    [[scenario.method]]
    key = "fca"; label = "Constrained MPC with FCA"; controller = "fca"; fault = "none"
    params = {}; figure = "3"
    [[scenario.segment]]
    name = "fault-free"; from_s = 0.0; to_s = 25.0; table = "1"
    paper_cost = {fca = 5.71}; paper_time_s = {fca = 0.08}     # "Unstable" allowed as a cost

Results: one Parquet file, the records of :func:`doa.simulation.runs.simulate` of every method stacked with a
``method`` column and the reference ``w_0..w_{k-1}``; the job configuration is stored as metadata.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from doa.core.errors import ScenarioError
from doa.core.fields import FieldReader
from doa.core.jobfiles import job_path, read_job
from doa.plant.model import Plant, load_plant
from doa.results.schema import read_table_checked, rows_digest, write_atomic
from doa.simulation.runs import Event, SimulationSpec, cost_js, simulate

STABLE_TOL = 0.05  # stable: final-10% error <= 5% of the segment's peak error
UNSTABLE_TOL = 0.5  # unstable: blew up, or final-10% error > 50% of the peak
BLOWUP = 1e6  # |x|_inf beyond which a run is stopped as diverged


@dataclass(frozen=True)
class Method:
    """One compared scheme: a controller with parameters under a fault."""

    key: str
    label: str
    controller: str
    fault: str
    params: dict = field(default_factory=dict)
    figure: str | None = None


@dataclass(frozen=True)
class Segment:
    """A time window evaluated in a table (seconds), with the paper's values per method key."""

    name: str
    from_s: float
    to_s: float
    table: str | None = None
    paper_cost: dict = field(default_factory=dict)
    paper_time_s: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Scenario:
    """A parsed ``[scenario]`` job."""

    name: str
    plant: Plant
    x0: np.ndarray
    duration_s: float
    methods: tuple[Method, ...]
    events: tuple[Event, ...] = ()
    segments: tuple[Segment, ...] = ()
    reference: dict = field(default_factory=lambda: {"kind": "zero"})
    enforce_rates: bool = True
    region: dict | None = None
    out: str = ""
    raw: dict = field(default_factory=dict)

    @property
    def steps(self) -> int:
        """Number of samples."""
        return int(round(self.duration_s / self.plant.Ts))

    def sample(self, t_s: float) -> int:
        """Sample index of time ``t_s`` seconds."""
        return int(round(t_s / self.plant.Ts))

    def reference_array(self, extra: int = 0) -> np.ndarray:
        """Return the output reference w(t), shape (steps + extra, k)."""
        return reference_signal(self.reference, self.plant, self.steps + extra)


def reference_signal(spec: dict, plant: Plant, steps: int) -> np.ndarray:
    """Return the reference w(t) (steps, k): ``zero``, or ``circle`` starting at the origin.

    ``circle``: ``w(t) = centre + r [sin ωt, -cos ωt]`` with centre ``(0, r)`` by default, ω = 2π/period,
    on outputs 0 and 1.
    """
    kind = spec.get("kind", "zero")
    t = np.arange(steps) * plant.Ts
    w = np.zeros((steps, plant.k))
    if kind == "zero":
        return w
    if kind == "circle":
        r = float(spec.get("radius", 0.1))
        per = float(spec.get("period_s", 20.0))
        if not (r > 0 and per > 0) or plant.k < 2:
            raise ScenarioError(f"reference circle: got radius {r!r}, period_s {per!r} on a plant with "
                                f"{plant.k} outputs, expected positive numbers and at least 2 outputs")
        cx, cy = spec.get("centre", [0.0, r])
        om = 2 * math.pi / per
        w[:, 0] = cx + r * np.sin(om * t)
        w[:, 1] = cy - r * np.cos(om * t)
        return w
    raise ScenarioError(f"field 'scenario.reference.kind': got {kind!r}, expected one of zero, circle")


# ------------------------------------------------------------------------------------------ parsing


def _need(p: Path, table: dict, key: str, kind, what: str, prefix: str = "scenario."):
    return FieldReader(p, ScenarioError).typed(table, key, prefix, kind, what)


SCENARIO_KEYS = {"name", "plant", "x0", "x0_deg", "duration_s", "enforce_rates", "out", "events", "reference",
                 "method", "segment", "region", "figures"}


def parse_scenario(table: dict, p: Path) -> Scenario:
    """Validate a ``[scenario]`` table (every error names the file, the field and the value)."""
    FieldReader(p, ScenarioError).known(table, SCENARIO_KEYS, "[scenario]")
    name = _need(p, table, "name", str, "a name")
    plant_ref = _need(p, table, "plant", str, "a plant name")
    if plant_ref.endswith(".toml"):  # a plant file: resolved against the job file
        plant_ref = job_path(p, plant_ref, "scenario.plant")
    plant = load_plant(plant_ref)
    if "x0_deg" in table:
        x0 = np.deg2rad(np.asarray(_need(p, table, "x0_deg", list, "a list of numbers"), dtype=float))
    else:
        x0 = np.asarray(table.get("x0", [0.0] * plant.n), dtype=float)
    if x0.shape != (plant.n,):
        raise ScenarioError(f"{p}: field 'scenario.x0': got {x0.size} values, expected {plant.n} "
                            f"(the states {', '.join(plant.state_names)})")
    dur = _need(p, table, "duration_s", (int, float), "a positive duration in seconds")
    if not dur > 0:
        raise ScenarioError(f"{p}: field 'scenario.duration_s': got {dur!r}, expected a positive duration")
    methods = []
    for i, mt in enumerate(table.get("method", [])):
        pre = f"scenario.method[{i}]."
        fault = _need(p, mt, "fault", str, "a fault name", pre)
        plant.fault(fault)
        methods.append(Method(key=_need(p, mt, "key", str, "a short key", pre),
                              label=str(mt.get("label", mt["key"])),
                              controller=_need(p, mt, "controller", str, "a controller name", pre),
                              fault=fault, params=dict(mt.get("params", {})),
                              figure=None if "figure" not in mt else str(mt["figure"])))
    if not methods:
        raise ScenarioError(f"{p}: field 'scenario.method': got none, "
                            "expected at least one [[scenario.method]]")
    from doa.controllers import controller_names

    for mt in methods:
        if mt.controller not in controller_names():
            raise ScenarioError(f"{p}: field 'scenario.method.controller': got {mt.controller!r}, "
                                f"expected one of {', '.join(controller_names())}")
    keys = [mt.key for mt in methods]
    if len(set(keys)) != len(keys):
        raise ScenarioError(f"{p}: field 'scenario.method.key': got duplicates in {keys}, "
                            "expected unique keys")
    events = []
    for i, ev in enumerate(table.get("events", [])):
        pre = f"scenario.events[{i}]."
        t_s = _need(p, ev, "t_s", (int, float), "a time in seconds", pre)
        kind = _need(p, ev, "kind", str, "fault, stick or reset", pre)
        if kind not in ("fault", "stick", "reset"):
            raise ScenarioError(f"{p}: field '{pre}kind': got {kind!r}, expected fault, stick or reset")
        act = ev.get("actuator")
        if kind == "stick" and (not isinstance(act, int) or not 1 <= act <= plant.m):
            raise ScenarioError(f"{p}: field '{pre}actuator': got {act!r}, "
                                f"expected an actuator in 1..{plant.m}")
        if kind == "fault":
            plant.fault(_need(p, ev, "fault", str, "a fault name", pre))
        events.append(Event(int(round(t_s / plant.Ts)), kind, fault=ev.get("fault"),
                            actuator=None if act is None else act - 1))
    segments = []
    for i, sg in enumerate(table.get("segment", [])):
        pre = f"scenario.segment[{i}]."
        a = _need(p, sg, "from_s", (int, float), "a time in seconds", pre)
        b = _need(p, sg, "to_s", (int, float), "a time in seconds", pre)
        if not 0 <= a < b <= dur:
            raise ScenarioError(f"{p}: field '{pre}to_s': got [{a}, {b}], "
                                f"expected 0 <= from_s < to_s <= {dur}")
        segments.append(Segment(_need(p, sg, "name", str, "a name", pre), float(a), float(b),
                                None if "table" not in sg else str(sg["table"]),
                                dict(sg.get("paper_cost", {})), dict(sg.get("paper_time_s", {}))))
    ref = dict(table.get("reference", {"kind": "zero"}))
    reference_signal(ref, plant, 1)  # validates
    region = table.get("region")
    if region is not None and region.get("method") not in keys:
        raise ScenarioError(f"{p}: field 'scenario.region.method': got {region.get('method')!r}, "
                            f"expected one of {keys}")
    out = f"results/{name}.parquet"  # the default: under the working folder, as an estimate's
    if "out" in table:
        out = job_path(p, _need(p, table, "out", str, "a path"), "scenario.out", output=True)
    return Scenario(name, plant, x0, float(dur), tuple(methods), tuple(events), tuple(segments), ref,
                    bool(table.get("enforce_rates", True)), region, out, raw=json.loads(json.dumps(table)))


def read_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario job file."""
    kind, table, p = read_job(path)
    if kind != "scenario":
        raise ScenarioError(f"{p}: expected a [scenario] job, got [{kind}]")
    return parse_scenario(table, p)


# ------------------------------------------------------------------------------------------ running


def run_scenario(sc: Scenario, on_event: Callable[[str, dict], None] | None = None) -> pd.DataFrame:
    """Simulate every method of ``sc``; return the stacked records (``method`` column, reference ``w_*``).

    ``on_event(kind, payload)``, if given, is called with ``kind = "method"`` after each method, the
    payload holding ``index``, ``total``, ``key``, ``samples``, ``final_status`` and ``wall_s``.
    """
    horizon = max(int(mt.params.get("N", sc.plant.defaults.N)) for mt in sc.methods)
    ref = sc.reference_array(horizon + 1)
    use_ref = sc.reference.get("kind", "zero") != "zero"
    parts = []
    for k, mt in enumerate(sc.methods):
        t0 = time.perf_counter()
        rec = simulate(SimulationSpec(sc.plant, mt.controller, mt.fault, sc.x0, sc.steps, events=sc.events,
                                      params=mt.params, reference=ref if use_ref else None,
                                      enforce_rates=sc.enforce_rates, blowup=BLOWUP))
        rec.insert(0, "method", mt.key)
        for i in range(sc.plant.k):
            rec[f"w_{i}"] = ref[rec.t.to_numpy(), i]
        rec["final_status"] = rec.attrs.get("final_status", "solved")
        rec.attrs = {}
        parts.append(rec)
        if on_event:
            on_event("method", {"index": k, "total": len(sc.methods), "key": mt.key, "samples": len(rec),
                                "final_status": str(rec.final_status.iloc[0]),
                                "wall_s": time.perf_counter() - t0})
    df = pd.concat(parts, ignore_index=True)
    df.attrs["scenario"] = sc.raw
    return df


def write_scenario(df: pd.DataFrame, sc: Scenario) -> Path:
    """Write the records to ``sc.out`` atomically (Parquet, configuration as metadata ``doa.scenario``).

    Metadata ``doa.kind = scenario`` and ``doa.rows_digest`` (:func:`doa.results.schema.rows_digest`) let the
    output discipline recognise the file and :func:`read_records` find a changed row.  The caller claims
    the output (:func:`doa.core.outputs.claim`).
    """
    table = pa.Table.from_pandas(df, preserve_index=False)
    table = table.replace_schema_metadata({b"doa.kind": b"scenario",
                                           b"doa.scenario": json.dumps(sc.raw).encode(),
                                           b"doa.plant_hash": sc.plant.content_hash.encode(),
                                           b"doa.rows_digest": rows_digest(table).encode()})
    return write_atomic(table, sc.out)


def read_records(path: str | Path) -> pd.DataFrame:
    """Read scenario records written by :func:`write_scenario` (``attrs['scenario']`` holds the job)."""
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"{path}: scenario results not found")
    try:
        meta = pq.read_schema(path).metadata or {}
    except (pa.ArrowException, OSError, ValueError, IndexError) as exc:
        raise ScenarioError(f"{path}: not a Parquet file ({type(exc).__name__})") from None
    if b"doa.scenario" not in meta:
        raise ScenarioError(f"{path}: not a scenario results file (no 'doa.scenario' metadata)")
    digest = meta.get(b"doa.rows_digest")
    want = {"rows_digest": digest.decode("ascii", "replace")} if digest else {}
    df = read_table_checked(path, want).to_pandas()
    try:
        df.attrs["scenario"] = json.loads(meta[b"doa.scenario"])
    except (ValueError, UnicodeDecodeError):
        raise ScenarioError(f"{path}: corrupted scenario results file (metadata 'doa.scenario')") from None
    return df


# ------------------------------------------------------------------------------------------ tables


def classify(seg: pd.DataFrame, plant: Plant, reached: bool, stopped: str | None) -> str:
    """``stable`` / ``bounded`` / ``unstable`` / ``not reached`` from the output error of a segment.

    stable: the largest ``|y - w|_inf`` over the last 10% of the segment is at most 5% of its peak in the
    segment; unstable: the run diverged (``|x|_inf > 1e6``) or failed in the segment, or that final error
    is above 50% of the peak; otherwise bounded (a tracking error that neither grows nor vanishes).
    """
    if not reached:
        return "not reached"
    if stopped is not None:
        return "unstable" if stopped == "blew_up" else f"failed ({stopped})"
    e = np.abs(seg[[f"y_{i}" for i in range(plant.k)]].to_numpy()
               - seg[[f"w_{i}" for i in range(plant.k)]].to_numpy()).max(axis=1)
    peak = e.max()
    tail = e[-max(1, len(e) // 10):].max()
    if peak == 0 or tail <= STABLE_TOL * peak:
        return "stable"
    return "unstable" if tail > UNSTABLE_TOL * peak else "bounded"


def segment_rows(df: pd.DataFrame, sc: Scenario, seg: Segment) -> list[dict]:
    """One row per method for one segment: J_s, stability, discrepancy, timing, and the paper's values."""
    a, b = sc.sample(seg.from_s), sc.sample(seg.to_s)
    rows = []
    for mt in sc.methods:
        rec = df[df.method == mt.key]
        part = rec[(rec.t >= a) & (rec.t < b)]
        last_t = int(rec.t.max())
        final = str(rec.final_status.iloc[0])
        stopped_here = final != "solved" and a <= last_t < b
        reached = len(part) > 0
        full = reached and not stopped_here and (last_t >= b - 1)
        status = classify(part, sc.plant, reached, final if stopped_here else None)
        ref = None
        if sc.reference.get("kind", "zero") != "zero":
            ref = np.zeros((int(rec.t.max()) + 1, sc.plant.k))
            ref[rec.t.to_numpy()] = rec[[f"w_{i}" for i in range(sc.plant.k)]].to_numpy()
        js = cost_js(rec, sc.plant, a, b, reference=ref) if reached else math.nan
        dv = (np.abs(part[[f"vd_{i}" for i in range(sc.plant.d)]].to_numpy()
                     - part[[f"v_{i}" for i in range(sc.plant.d)]].to_numpy()).max() if reached else math.nan)
        pc = seg.paper_cost.get(mt.key, math.nan)
        rows.append({
            "condition": seg.name, "method": mt.label, "key": mt.key,
            "J_s": js if full else math.nan, "J_s_partial": js if reached and not full else math.nan,
            "stability": status, "max_v_discrepancy": dv,
            "median_us": float(part.solve_us.median()) if reached else math.nan,
            "p95_us": float(part.solve_us.quantile(0.95)) if reached else math.nan,
            "paper_J_s": pc, "paper_time_s": seg.paper_time_s.get(mt.key, math.nan),
        })
    return rows


def scenario_tables(df: pd.DataFrame, sc: Scenario) -> dict[str, pd.DataFrame]:
    """Tables by name (``table`` of each segment, or the segment name) of :func:`segment_rows`."""
    out: dict[str, list] = {}
    for seg in sc.segments:
        out.setdefault(seg.table or seg.name, []).extend(segment_rows(df, sc, seg))
    return {k: pd.DataFrame(v) for k, v in out.items()}
