"""Margin jobs (``[margin]`` job files): which scalar of which experiment is bisected, read and validated.

A margin job holds common keys and a list of scans; each scan bisects one scalar per method::

    [margin]
    name = "margin-example1"
    plant = "admire"                          # the fixed-fault (certified) scans
    x0_deg = [5.0, 5.0, 20.0, 10.0, 5.0]      # or x0 = [...] in the plant's units
    controllers = ["fca", "standard", "unconstrained"]
    fallback = "skip"                         # or "simulated": decide what the certificates cannot
    out = "results/margin-example1.parquet"   # figures beside it (or figures = "folder")
    [[margin.scan]]
    name = "x0-scale"
    scalar = "x0_scale"
    conditions = [{ fault = "none" }, { fault = "stuck", stuck_position_deg = -30.0 }]
    rays = "sphere:16"                        # other directions beside x0 (optional)
    [[margin.scan]]
    name = "tighter-x0"
    scalar = "x0_scale"
    scenario = "jobs/example1-admire.toml"    # a scenario scan: decided by simulation
    segment = "tighter range"                 # default: every segment of the scenario
    range = [0.25, 4.0]
    point = 1.0

Scalars (:data:`SCALARS`) and who decides them: a scan without ``scenario`` is a fixed fault, decided by
the estimator's certificates (``x0_scale`` through :func:`doa.estimator.batch.estimate` along the ray of x0,
``stuck_position`` and ``limit_scale`` by certified runs from a fixed x0); a scan with ``scenario`` is
decided by simulating the scenario and classifying its segments (:func:`doa.simulation.scenarios.classify`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from doa.core.errors import MarginError
from doa.core.fields import REQUIRED, FieldReader
from doa.core.jobfiles import job_path
from doa.plant.faultparams import FAULT_PARAMS
from doa.plant.model import Plant, load_plant

SCALARS = ("x0_scale", "stuck_position", "limit_scale", "event_time", "ref_period", "ref_radius")
CERTIFIED_SCALARS = ("x0_scale", "stuck_position", "limit_scale")
UNITS = {"x0_scale": "× x0", "limit_scale": "× limits", "event_time": "s", "ref_period": "s",
         "ref_radius": "m", "stuck_position": ""}
SEEKS = ("largest", "smallest")
POSITIVE = ("x0_scale", "limit_scale", "ref_period", "ref_radius")  # scalars whose values must be > 0
FALLBACKS = ("skip", "simulated")
JOB_KEYS = {"name", "plant", "x0", "x0_deg", "controllers", "tol", "max_steps", "jobs", "out", "figures",
            "fallback", "sim_duration_s", "scan"}
SCAN_KEYS = {"name", "scalar", "title", "point", "range", "seek", "tol", "grid", "unit", "controllers",
             "conditions", "x0_scale", "rays", "seed", "outputs", "doa_figures", "scenario", "methods",
             "segment", "accept", "event", "fault"}
CONDITION_KEYS = {"fault", "label", *FAULT_PARAMS, "stuck_position_deg"}


@dataclass(frozen=True)
class Condition:
    """A fixed actuator condition: a plant fault modified by fault parameters (doa.plant.faultparams)."""

    label: str
    fault: str
    fault_params: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Scan:
    """One scalar bisected per method; ``scenario`` set means decided by simulation.

    Values (``point``, ``range``, thresholds) are in the scan's display unit; :meth:`native` converts
    a value to the plant's unit (degrees to radians for ``unit = "deg"``).
    """

    name: str
    scalar: str
    title: str
    unit: str
    point: float
    range: tuple[float, float] | None
    seeks: tuple[str, ...]
    tol: float
    grid: int
    controllers: tuple[str, ...] = ()
    conditions: tuple[Condition, ...] = ()
    x0_scale: float = 1.0
    rays: str | None = None
    seed: int = 0
    outputs: tuple[int, int] = (0, 1)
    doa_figures: bool = False
    scenario: object = None  # doa.simulation.scenarios.Scenario
    methods: tuple[str, ...] = ()
    segments: tuple[str, ...] = ()
    accept: tuple[str, ...] = ("stable",)
    event: int | None = None  # 0-based index into the scenario's events
    fault: str | None = None  # the scenario fault a stuck_position / limit_scale scan modifies

    @property
    def certified(self) -> bool:
        """Whether the scan is a fixed fault (estimator) rather than a scenario (simulation)."""
        return self.scenario is None

    def native(self, value: float) -> float:
        """``value`` in the plant's unit."""
        return math.radians(value) if self.unit == "deg" else float(value)


@dataclass(frozen=True)
class MarginJob:
    """A parsed ``[margin]`` job."""

    name: str
    plant: Plant | None
    x0: np.ndarray | None
    scans: tuple[Scan, ...]
    tol: float = 1e-3
    max_steps: int = 2000
    jobs: int = 2
    out: str = ""
    figures: str | None = None
    fallback: str = "skip"
    sim_duration_s: float = 60.0
    raw: dict = field(default_factory=dict)


def _get(p: Path, table: dict, key: str, kind, what: str, default, prefix: str):
    return FieldReader(p, MarginError).typed(table, key, prefix, kind, what, default)


_REQUIRED = REQUIRED
_NUM = (int, float)


def _x0(p: Path, table: dict, plant: Plant) -> np.ndarray:
    if "x0_deg" in table:
        vals = _get(p, table, "x0_deg", list, "a list of numbers", None, "margin.")
        x0 = np.deg2rad(np.asarray(vals, dtype=float))
    else:
        x0 = np.asarray(_get(p, table, "x0", list, "a list of numbers", _REQUIRED, "margin."), dtype=float)
    if x0.shape != (plant.n,) or not np.all(np.isfinite(x0)) or not np.any(x0):
        raise MarginError(f"{p}: field 'margin.x0': got {x0.tolist()}, expected {plant.n} finite numbers, "
                          f"not all zero (the states {', '.join(plant.state_names)})")
    return x0


def _condition(p: Path, c: dict, plant: Plant, pre: str) -> Condition:
    if not isinstance(c, dict):
        raise MarginError(f"{p}: field '{pre}': got {c!r}, expected a table like {{fault = \"none\"}}")
    FieldReader(p, MarginError).known(c, CONDITION_KEYS, pre)
    fault = _get(p, c, "fault", str, "a fault name", _REQUIRED, pre + ".")
    plant.fault(fault)
    fp = {k: c[k] for k in FAULT_PARAMS if k in c}
    if "stuck_position_deg" in c:
        deg = _get(p, c, "stuck_position_deg", _NUM, "a position in degrees", None, pre + ".")
        fp["stuck_position"] = math.radians(deg)
    label = c.get("label")
    if label is None:
        extra = [f"{c['stuck_position_deg']:g}°" if "stuck_position_deg" in c else None,
                 f"at {fp['stuck_position']:g}" if "stuck_position" in c else None,
                 f"act. {fp['stuck_actuator']}" if "stuck_actuator" in fp else None,
                 f"× {fp['limit_scale']:g}" if "limit_scale" in fp else None]
        label = " ".join([fault, *[e for e in extra if e]])
    return Condition(str(label), fault, fp)


def _range(p: Path, s: dict, pre: str, required: bool) -> tuple[float, float] | None:
    r = _get(p, s, "range", list, "two numbers [lo, hi] with lo < hi", _REQUIRED if required else None, pre)
    if r is None:
        return None
    numbers = all(isinstance(v, _NUM) and not isinstance(v, bool) and math.isfinite(v) for v in r)
    if len(r) != 2 or not numbers or not r[0] < r[1]:
        raise MarginError(f"{p}: field '{pre}range': got {r!r}, expected two finite numbers [lo, hi] with "
                          f"lo < hi")
    return float(r[0]), float(r[1])


def parse_scan(p: Path, s: dict, i: int, job: dict, plant: Plant | None) -> Scan:
    """Validate one ``[[margin.scan]]`` table (errors name the file, the field and the value)."""
    pre = f"margin.scan[{i}]."
    if not isinstance(s, dict):
        raise MarginError(f"{p}: field 'margin.scan[{i}]': got {s!r}, expected a table")
    FieldReader(p, MarginError).known(s, SCAN_KEYS, pre[:-1])
    name = _get(p, s, "name", str, "a name", _REQUIRED, pre)
    scalar = _get(p, s, "scalar", str, "a scalar name", _REQUIRED, pre)
    if scalar not in SCALARS:
        raise MarginError(f"{p}: field '{pre}scalar': got {scalar!r}, expected one of {', '.join(SCALARS)}")
    scenario = None
    if "scenario" in s:
        from doa.simulation.scenarios import read_scenario

        ref = _get(p, s, "scenario", str, "a scenario job file", None, pre)
        scenario = read_scenario(job_path(p, ref, pre + "scenario"))  # resolved against this job file
    elif scalar not in CERTIFIED_SCALARS:
        raise MarginError(f"{p}: field '{pre}scalar': got {scalar!r} without a scenario, expected one of "
                          f"{', '.join(CERTIFIED_SCALARS)} (or give '{pre}scenario')")
    elif plant is None:
        raise MarginError(f"{p}: scan {name!r} is a fixed fault: it needs 'margin.plant' and 'margin.x0'")
    unit = _get(p, s, "unit", str, "deg, or omit for the plant's unit", "", pre)
    if unit not in ("", "deg") or (unit and scalar != "stuck_position"):
        raise MarginError(f"{p}: field '{pre}unit': got {unit!r}, expected 'deg' (stuck_position only) or "
                          f"no unit")
    seeks = _get(p, s, "seek", (str, list), "largest, smallest or both in a list", "largest", pre)
    seeks = tuple([seeks] if isinstance(seeks, str) else seeks)
    if not seeks or any(k not in SEEKS for k in seeks):
        raise MarginError(f"{p}: field '{pre}seek': got {s.get('seek')!r}, expected largest, smallest or "
                          f"both")
    x0_estimated = scenario is None and scalar == "x0_scale"
    rng = _range(p, s, pre, required=not x0_estimated)
    point = _get(p, s, "point", _NUM, "a number (the paper's value)",
                 1.0 if scalar == "x0_scale" else _REQUIRED, pre)
    if rng is not None and not rng[0] <= point <= rng[1]:
        raise MarginError(f"{p}: field '{pre}point': got {point!r}, expected a value in the range "
                          f"{list(rng)}")
    if rng is not None and scalar in POSITIVE and not rng[0] > 0:
        raise MarginError(f"{p}: field '{pre}range': got {list(rng)}, expected positive values for {scalar}")
    if rng is not None and scalar == "event_time" and not (0 <= rng[0] and rng[1] < scenario.duration_s):
        raise MarginError(f"{p}: field '{pre}range': got {list(rng)}, expected times in [0, "
                          f"{scenario.duration_s}) s")
    tol = _get(p, s, "tol", _NUM, "a relative tolerance in (0, 1)", job.get("tol", 1e-3), pre)
    if not 0 < tol < 1:
        raise MarginError(f"{p}: field '{pre}tol': got {tol!r}, expected a relative tolerance in (0, 1)")
    grid = _get(p, s, "grid", int, "a non-negative number of scan points", 0, pre)
    if grid < 0:
        raise MarginError(f"{p}: field '{pre}grid': got {grid!r}, expected a non-negative number of scan "
                          f"points")
    kw = dict(name=name, scalar=scalar, title=str(s.get("title", name)), unit=unit or UNITS[scalar],
              point=float(point), range=rng, seeks=seeks, tol=float(tol), grid=grid)
    if scenario is None:
        return Scan(**kw, **_certified_parts(p, s, pre, job, plant, scalar))
    return Scan(**kw, **_scenario_parts(p, s, pre, scenario, scalar))


def _certified_parts(p: Path, s: dict, pre: str, job: dict, plant: Plant, scalar: str) -> dict:
    from doa.controllers import controller_names

    ctls = tuple(_get(p, s, "controllers", list, "a list of controller names",
                      job.get("controllers", ["fca", "standard"]), pre))
    for c in ctls:
        if c not in controller_names():
            raise MarginError(f"{p}: field '{pre}controllers': got {c!r}, expected one of "
                              f"{', '.join(controller_names())}")
    conds = _get(p, s, "conditions", list, "a list of tables {fault = ...}", _REQUIRED, pre)
    if not conds:
        raise MarginError(f"{p}: field '{pre}conditions': got [], expected at least one condition")
    conditions = tuple(_condition(p, c, plant, f"{pre}conditions[{j}]") for j, c in enumerate(conds))
    if scalar in ("stuck_position", "limit_scale"):
        for c in conditions:
            if scalar in c.fault_params:
                raise MarginError(f"{p}: field '{pre}conditions': condition {c.label!r} fixes {scalar}, "
                                  f"the scalar "
                                  "this scan bisects")
    if scalar in ("stuck_position", "limit_scale"):
        from doa.plant.faultparams import apply_fault_params

        point = _get(p, s, "point", _NUM, "a number", 1.0, pre)
        native = math.radians(point) if s.get("unit") == "deg" else float(point)
        for c in conditions:  # a fault this scalar cannot modify fails here, not mid-run
            apply_fault_params(plant, {**c.fault_params, scalar: native}, (c.fault,))
    rays = _get(p, s, "rays", str, "a ray spec grid:K or sphere:K", None, pre)
    outputs = tuple(_get(p, s, "outputs", list, "two output indices", [0, 1], pre))
    if rays is not None:
        from doa.estimator.rays import make_rays

        make_rays(rays, plant.C, 0, outputs)  # validates the spec
    x0s = _get(p, s, "x0_scale", _NUM, "a positive scale of x0", 1.0, pre)
    if not x0s > 0:
        raise MarginError(f"{p}: field '{pre}x0_scale': got {x0s!r}, expected a positive scale of x0")
    return dict(controllers=ctls, conditions=conditions, x0_scale=float(x0s), rays=rays,
                seed=_get(p, s, "seed", int, "an integer seed", 0, pre), outputs=outputs,
                doa_figures=_get(p, s, "doa_figures", bool, "true or false", False, pre))


def _scenario_parts(p: Path, s: dict, pre: str, sc, scalar: str) -> dict:
    keys = [m.key for m in sc.methods]
    methods = tuple(_get(p, s, "methods", list, "a list of the scenario's method keys", keys, pre))
    bad = [m for m in methods if m not in keys]
    if bad or not methods:
        raise MarginError(f"{p}: field '{pre}methods': got {list(methods)}, expected keys of the scenario: "
                          f"{', '.join(keys)}")
    names = [g.name for g in sc.segments] or ["whole run"]
    seg = _get(p, s, "segment", (str, list), "a segment name or a list of them", names, pre)
    segs = tuple([seg] if isinstance(seg, str) else seg)
    if not segs or any(g not in names for g in segs):
        raise MarginError(f"{p}: field '{pre}segment': got {seg!r}, expected names of the scenario's "
                          f"segments: "
                          f"{', '.join(names)}")
    accept = tuple(_get(p, s, "accept", list, "a list of classes (stable, bounded)", ["stable"], pre))
    if not accept or any(a not in ("stable", "bounded") for a in accept):
        raise MarginError(f"{p}: field '{pre}accept': got {list(accept)}, expected classes among stable, "
                          f"bounded")
    event = None
    if scalar == "event_time":
        e = _get(p, s, "event", int, f"a 1-based index into the scenario's {len(sc.events)} events",
                 _REQUIRED, pre)
        if not 1 <= e <= len(sc.events):
            raise MarginError(f"{p}: field '{pre}event': got {e!r}, expected an index in 1..{len(sc.events)}")
        event = e - 1
    fault = None
    if scalar in ("stuck_position", "limit_scale"):
        fault = _get(p, s, "fault", str, "the name of the scenario fault to modify", _REQUIRED, pre)
        if scalar == "stuck_position" and len(sc.plant.fault(fault).stuck) != 1:
            raise MarginError(f"{p}: field '{pre}fault': got {fault!r} with "
                              f"{len(sc.plant.fault(fault).stuck)} "
                              "stuck actuators, expected a fault with one stuck actuator")
        sc.plant.fault(fault)
    if scalar in ("ref_period", "ref_radius") and sc.reference.get("kind", "zero") != "circle":
        raise MarginError(f"{p}: field '{pre}scalar': got {scalar!r} on a scenario without a circle "
                          f"reference")
    return dict(scenario=sc, methods=methods, segments=segs, accept=accept, event=event, fault=fault)


def parse_margin_job(table: dict, p: Path) -> MarginJob:
    """Validate a ``[margin]`` table."""
    import json

    FieldReader(p, MarginError).known(table, JOB_KEYS, "[margin]")
    name = _get(p, table, "name", str, "a name", _REQUIRED, "margin.")
    plant = x0 = None
    if "plant" in table:
        ref = _get(p, table, "plant", str, "a plant name", None, "margin.")
        plant = load_plant(job_path(p, ref, "margin.plant") if ref.endswith(".toml") else ref)
        x0 = _x0(p, table, plant)
    fallback = _get(p, table, "fallback", str, "skip or simulated", "skip", "margin.")
    if fallback not in FALLBACKS:
        raise MarginError(f"{p}: field 'margin.fallback': got {fallback!r}, expected one of "
                          f"{', '.join(FALLBACKS)}")
    max_steps = _get(p, table, "max_steps", int, "a positive integer", 2000, "margin.")
    jobs = _get(p, table, "jobs", int, "a positive integer", 2, "margin.")
    dur = _get(p, table, "sim_duration_s", _NUM, "a positive duration in seconds", 60.0, "margin.")
    for key, v in (("max_steps", max_steps), ("jobs", jobs), ("sim_duration_s", dur)):
        if not v > 0:
            raise MarginError(f"{p}: field 'margin.{key}': got {v!r}, expected a positive number")
    scans = _get(p, table, "scan", list, "a list of [[margin.scan]] tables", _REQUIRED, "margin.")
    if not scans:
        raise MarginError(f"{p}: field 'margin.scan': got none, expected at least one [[margin.scan]]")
    parsed = tuple(parse_scan(p, s, i, table, plant) for i, s in enumerate(scans))
    names = [s.name for s in parsed]
    if len(set(names)) != len(names):
        raise MarginError(f"{p}: field 'margin.scan.name': got duplicates in {names}, expected unique names")
    out = f"results/{name}.parquet"  # the default: under the working folder, as an estimate's
    if "out" in table:
        out = job_path(p, _get(p, table, "out", str, "a path", None, "margin."), "margin.out", output=True)
    figures = _get(p, table, "figures", str, "a folder path", None, "margin.")
    if figures is not None:
        figures = job_path(p, figures, "margin.figures", output=True)
    return MarginJob(name, plant, x0, parsed, float(table.get("tol", 1e-3)), max_steps, jobs, out, figures,
                     fallback, float(dur), raw=json.loads(json.dumps(table)))


def read_margin_job(path: str | Path) -> MarginJob:
    """Read and validate a margin job file."""
    from doa.core.jobfiles import read_job

    kind, table, p = read_job(path)
    if kind != "margin":
        raise MarginError(f"{p}: expected a [margin] job, got [{kind}]")
    return parse_margin_job(table, p)
