"""Parameter sweeps: one estimate per point of a grid of controller and fault parameters.

A ``[sweep]`` job holds the keys of an ``[estimate]`` job plus the points, as a Cartesian product or as an
explicit list::

    [sweep]
    plant = "mimo2x5"
    faults = ["none", "tighter", "stuck"]
    rays = "grid:24"
    out = "results/horizon-sweep.parquet"
    figures = "results/horizon"              # optional: folder of the figures (default: beside ``out``)
    [sweep.grid]                             # Cartesian product, in the order written
    N = [3, 5, 8, 10, 15, 20]
    # or, instead of [sweep.grid]:  points = [{N = 3, Q_scale = 2.0}, {N = 10}]

Parameters (:func:`~doa.sweep.points.sweep_param_names`): controller parameters, as each controller registers
them (:func:`doa.controllers.register`): ``N``, ``Q_scale``, ``R_scale``, ``max_iter``
(both controllers; ``max_iter`` a solver budget in piqp iterations per sample, or ``"exact"`` for exact
solves), ``W_p`` (FCA-MPC's allocator weight: m positive diagonal entries, or an m×m matrix) and
``target`` (standard MPC's steady-state target, ``steady`` or ``zero``); fault parameters of
:mod:`doa.plant.faultparams` (``stuck_actuator``, ``stuck_position``, ``limit_scale``,
``effectiveness_actuator``, ``effectiveness``); what the controller knows (:data:`BELIEF_PARAMS`:
``believed``, a fault of the plant, derived by the point's fault parameters when it is one of the job's
faults, and ``detection_delay``, samples; the :class:`~doa.estimator.batch.EstimateConfig` fields of those
names); the robust knobs (:data:`~doa.sweep.points.ROBUST_PARAMS`: ``disturbance_scale`` of the job's
``disturbances``, ``mismatch_A`` / ``mismatch_B`` scaling the true plant's ``A`` / ``B`` and ``stuck_error``,
the believed stuck position minus the true one; :mod:`doa.plant.mismatch`).
A parameter enters a run's configuration hash only when it is set, so sweeps that do not use the newer
parameters keep their hashes (and their stored rows).

Every (point, controller) is one :func:`doa.estimator.batch.estimate` with only the parameters that controller
accepts, in its own results file ``<out>.runs/<controller>-<digest>.parquet``; its configuration hash covers
every parameter value, so a rerun computes only what is missing, a new point only its own rays, and a
changed value never reuses a stale row.  Two points that are the same for a controller (``W_p`` for
standard MPC) share its run.  A fault that cannot be realised at a point (the origin not admissible for the
allocator or for standard MPC's target) is recorded as infeasible, not simulated.  The merged file ``out``
holds every row with one column per swept parameter, and the metadata ``doa.sweep_params`` and
``doa.infeasible``.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd

from doa._version import __version__
from doa.controllers import controller_info
from doa.core.errors import FaultError, JobError
from doa.core.fields import FieldReader
from doa.core.jobfiles import JOB_KINDS, check_sweep_size
from doa.estimator.batch import BELIEF_COLUMNS, EstimateConfig, ResolvedEstimate, belief_args, estimate
from doa.estimator.config import resolve_checked
from doa.estimator.jobs import ESTIMATE_KEYS, estimate_config
from doa.estimator.robust import robust_setup
from doa.estimator.worker import closed_loop, params_for, reserve_loops
from doa.plant.faultparams import FAULT_PARAMS, derive_plant
from doa.plant.model import Plant, resolve_plant
from doa.results.schema import read_results, schema, to_table, write_atomic
from doa.sweep.points import (  # noqa: F401  (re-exported: the sweep parameters live there)
    BELIEF_PARAMS,
    EXACT,
    ROBUST_PARAMS,
    check_value,
    column_types,
    column_value,
    controller_params,
    expand,
    sweep_param_names,
)


def check_sweep_rays(base: EstimateConfig) -> None:
    """Refuse ``strata:K`` rays: their second stage is allocated per estimate (see README, assumptions)."""
    if str(base.rays).startswith("strata:"):
        raise JobError(f"rays: got {base.rays!r} in a sweep, expected grid:K, sphere:K or a directions file "
                       "(strata rays allocate their second stage per estimate, so the points of a sweep and "
                       "its two controllers would not share directions)")


@dataclass(frozen=True)
class Sweep:
    """A base estimate and the points of the sweep (dicts of parameter values, in the order given).

    The base configuration is validated here, once (every run's configuration is derived from it).
    ``plant`` is the base plant when the caller has it loaded already (else it is loaded once, by name).
    """

    base: EstimateConfig
    names: tuple[str, ...]
    points: tuple[dict, ...]
    plant: Plant | None = field(default=None, compare=False)

    def __post_init__(self):
        self.base.validate()
        check_sweep_rays(self.base)

    def load_plant(self) -> Plant:
        """Return the base plant: the one given, else loaded (name, file or Plant) — call it once."""
        return self.plant if self.plant is not None else resolve_plant(self.base.plant)


@dataclass(frozen=True)
class Run:
    """One (point, controller) estimate; ``faults`` are the feasible ones, ``infeasible`` the others.

    ``resolved`` is the run resolved once, at planning (None when no fault is feasible: nothing to run).
    """

    point: int
    controller: str
    config: EstimateConfig
    infeasible: tuple[tuple[str, str], ...]  # (fault, reason)
    resolved: ResolvedEstimate | None = field(default=None, compare=False)


# ------------------------------------------------------------------------------------------ points


def _controller_params(point: dict, base: dict, controller: str) -> dict:
    """Select what ``controller`` accepts of the base parameters and the point (the point wins)."""
    declared = controller_info(controller).sweep  # what the controller registered as sweepable
    merged = {**base, **{k: v for k, v in point.items() if k in declared}}
    if merged.get("max_iter") == EXACT:
        del merged["max_iter"]  # exact solves: the parameter left out, as in a plain estimate
    out = params_for(controller, merged)  # from the controller's signature, as a plain estimate does
    if "W_p" in out and np.ndim(out["W_p"]) == 1:
        out["W_p"] = np.diag(np.asarray(out["W_p"], dtype=float)).tolist()
    return out


def plan(sweep: Sweep, plant: Plant | None = None) -> list[Run]:
    """Every (point, controller) estimate of ``sweep``, resolved once, its infeasible faults found up front.

    Bad parameter values raise here, before anything is simulated.  Resolved once: the base plant loaded once
    (or ``plant``, loaded by the caller), each point's faults derived and checked once, the rays made once,
    each (point, controller, fault) closed loop built once, into this process's loop cache, which holds every
    loop of a sweep of up to :data:`doa.estimator.worker.MAX_LOOPS_DISPATCHER` loops (a larger sweep builds a
    run's evicted loops again when it runs: at ~0.2 MB each, they are not all kept).
    """
    from doa.estimator.rays import ray_source

    base = sweep.base
    plant0 = plant if plant is not None else sweep.load_plant()
    faults = base.faults or tuple(plant0.faults)
    for f in (*faults, *([base.believed] if base.believed else [])):
        plant0.fault(f)
    rays = ray_source(base.rays, plant0.C, base.seed, tuple(base.outputs), base.directions, base.force)
    reserve_loops(len(sweep.points) * len(base.controllers) * len(faults))
    out = Path(base.out) if base.out else base.default_out()
    runs = []
    for i, point in enumerate(sweep.points):
        fp = {k: v for k, v in point.items() if k in FAULT_PARAMS}
        plant = derive_plant(plant0, fp, faults)  # the values were checked by expand (doa.sweep.points)
        belief = {k: v for k, v in point.items() if k in BELIEF_PARAMS}
        robust = {k: float(v) for k, v in point.items() if k in ROBUST_PARAMS}
        for c in base.controllers:
            params = _controller_params(point, base.params, c)
            cfg = replace(base, controllers=(c,), params=params, fault_params=fp, **belief, **robust)
            feasible, bad = [], []
            # the loop the run will use (disturbance, true plant, mismatch: built once, into the cache)
            design, robust_kw, _ = robust_setup(cfg, plant)
            for f in faults:
                try:
                    closed_loop(design, f, c, params, base.max_steps, **belief_args(cfg), **robust_kw)
                    feasible.append(f)
                except FaultError as exc:
                    bad.append((f, str(exc)))
            key = {"c": c, "params": params, "fault_params": fp, "faults": feasible}
            set_belief = belief_args(cfg, only_set=True)
            if set_belief:  # only when set: the run files of sweeps without it keep their names
                key["belief"] = set_belief
            if robust:  # likewise: a robust knob names the run only when the sweep sets it
                key["robust"] = robust
            digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]
            cfg = replace(cfg, faults=tuple(feasible),
                          out=str(out.parent / f"{out.name}.runs" / f"{c}-{digest}.parquet"))
            resolved = resolve_checked(cfg, plant, rays) if feasible else None
            runs.append(Run(i, c, resolved.config if resolved else cfg, tuple(bad), resolved))
    return runs


# -------------------------------------------------------------------------------------------- run


def run_sweep(sweep: Sweep, on_run: Callable[[int, int, Run, dict], None] | None = None,
              progress: Callable[[int, int], None] | None = None) -> pd.DataFrame:
    """Run (or resume) every point of ``sweep`` and return the merged rows, also written to its ``out``.

    Parameters
    ----------
    on_run : callable ``(index, total, run, info)``, optional
        Called after each run; ``info`` holds ``computed`` (rays searched now), ``rows`` and ``wall_s``.
    progress : callable ``(done, total)``, optional
        Passed to each :func:`~doa.estimator.batch.estimate`.

    Returns
    -------
    pandas.DataFrame
        The rows of every run with one column per swept parameter; ``df.attrs`` holds the metadata plus
        ``computed`` (rays searched in this call) and ``infeasible`` (list of dicts).
    """
    from doa.core.outputs import claim

    base = sweep.base
    with claim(Path(base.out) if base.out else base.default_out(), "sweep", base.force) as out:
        return _run_sweep(sweep, out, on_run, progress)


def _run_sweep(sweep: Sweep, out: Path, on_run, progress) -> pd.DataFrame:
    base = sweep.base
    plant = sweep.load_plant()
    runs = plan(sweep, plant)
    frames, infeasible, done_hashes, computed = [], [], {}, 0
    previous: dict[str, dict] = {}  # controller -> previous point's (fault, controller, ray) -> (r_lo, r_ncr)
    for k, run in enumerate(runs):
        point = sweep.points[run.point]
        # believed and detection_delay are columns of every row already (the estimate writes them)
        cols = {name: column_value(name, point.get(name)) for name in sweep.names
                if name not in BELIEF_PARAMS}
        for fault, reason in run.infeasible:
            known = {"believed": run.config.believed or fault, "detection_delay": run.config.detection_delay}
            infeasible.append({**cols, **{k: known[k] for k in sweep.names if k in BELIEF_PARAMS},
                               "fault": fault, "controller": run.controller, "reason": reason})
        info = {"computed": 0, "rows": 0, "wall_s": 0.0}
        if run.resolved is not None:
            seen = []
            t0 = time.perf_counter()

            def track(done, total, _seen=seen):
                _seen.append((done, total))
                if progress:
                    progress(done, total)

            # each ray's search starts from the same ray at the previous point (only the run counts change)
            df = estimate(run.resolved, progress=track, guesses=previous.get(run.controller))
            ok = df[df.status.isin(("ok", "ok_simulated")) & (df.r_lo > 0)]
            keys = zip(ok.fault, ok.controller, ok.ray.astype(int), strict=True)
            radii = zip(ok.r_lo.astype(float), ok.r_ncr.astype(float), strict=True)
            previous[run.controller] = dict(zip(keys, radii, strict=True))
            info = {"computed": seen[0][1] - seen[0][0], "rows": len(df), "wall_s": time.perf_counter() - t0}
            computed += info["computed"]
            done_hashes[run.config.out] = df.attrs["config_hash"]
            df.attrs = {}
            frames.append(df.assign(**cols))
        if on_run:
            on_run(k, len(runs), run, info)
    extra = {**BELIEF_COLUMNS, **{name: column_types()[name] for name in sweep.names}}
    sch = schema(plant.n, plant.k, extra)
    rows = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=sch.names)
    record = {"kind": "sweep", "plant": plant.name, "plant_hash": plant.content_hash,
              "faults": list(base.faults or plant.faults), "controllers": list(base.controllers),
              "rays": base.rays if not base.directions else "directions", "outputs": list(base.outputs),
              "tol": base.tol,
              "seed": base.seed, "max_steps": base.max_steps, "r_cap": base.r_cap, "params": base.params,
              **belief_args(base, only_set=True),  # only when set: older sweeps keep their hash
              "names": list(sweep.names), "points": list(sweep.points),
              "runs": sorted(done_hashes.values())}
    text = json.dumps(record, sort_keys=True, default=str)
    meta = {"version": __version__, "config": text,
            "config_hash": hashlib.sha256(text.encode()).hexdigest()[:16], "plant_hash": plant.content_hash,
            "seed": base.seed, "sweep_params": json.dumps(list(sweep.names)),
            "infeasible": json.dumps(infeasible)}
    write_atomic(to_table(rows, sch, meta), out)
    result = read_sweep(out)
    result.attrs["path"] = str(out)
    result.attrs["computed"] = computed
    return result


def read_sweep(path: str | Path) -> pd.DataFrame:
    """Read a results file; for a sweep, ``attrs['sweep_params']`` and ``attrs['infeasible']`` are parsed."""
    df = read_results(path)
    for key in ("sweep_params", "infeasible"):
        if isinstance(df.attrs.get(key), str):
            df.attrs[key] = json.loads(df.attrs[key])
    return df


# --------------------------------------------------------------------------------------- job files


def sweep_from_table(table: dict, p: Path, **overrides) -> tuple[Sweep, str | None]:
    """Build a :class:`Sweep` from a ``[sweep]`` table (errors name the file and field)."""
    rest = {k: v for k, v in table.items() if k not in ("grid", "points")}
    FieldReader(p, JobError).known(table, ESTIMATE_KEYS | {"grid", "points"}, "[sweep]")
    try:
        base, figures = estimate_config(rest, p, **overrides)
    except JobError as exc:  # same keys as [estimate]: name the table this job uses
        raise JobError(str(exc).replace("[estimate]", "[sweep]").replace("'estimate.", "'sweep.")) from None
    if base.refine:  # the rounds of a refined estimate need its own file (doa.estimator.refine)
        raise JobError(f"{p}: field 'sweep.refine': got {base.refine!r}, expected 0 (refined rays are "
                       "computed for [estimate] jobs only)")
    plant = resolve_plant(base.plant)
    try:
        check_sweep_rays(base)
        check_sweep_size(table.get("grid"), table.get("points"), base.force)
        names, points = expand(table.get("grid"), table.get("points"), plant.m, tuple(plant.faults))
    except JobError as exc:
        raise JobError(f"{p}: {exc}") from None
    return Sweep(base, names, points, plant), figures


@dataclass(frozen=True)
class SweepOutcome:
    """What a ``[sweep]`` job produced.

    The merged rows (``attrs['path']``, ``attrs['computed']``), their :func:`doa.results.metrics.summarize`
    table, the figures written and the wall time of the run.
    """

    rows: pd.DataFrame
    summary: pd.DataFrame
    figures: tuple[Path, ...]
    wall_s: float


def sweep_job(table: dict, path: Path, jobs: int | None = None,
              on_event: Callable[[str, dict], None] | None = None, **overrides) -> SweepOutcome:
    """``doa run`` for a ``[sweep]`` job: run it, summarize it and write its figures.

    ``on_event(kind, payload)``, if given, is called with ``kind = "run"`` after each (point, controller)
    estimate; the payload holds ``index``, ``total``, ``controller``, ``point``, ``rows``, ``computed``,
    ``wall_s`` and ``infeasible`` (the faults not realisable at that point).  The figures and the summary
    go to the job's ``figures`` folder, or beside the results file, named after it
    (:func:`doa.sweep.figures.sweep_stem`).
    """
    from doa.results.metrics import summarize
    from doa.sweep.figures import sweep_stem, write_sweep_figures

    overrides = {k: (str(v) if isinstance(v, Path) else v) for k, v in overrides.items()}
    sweep, figures = sweep_from_table(table, path, jobs=jobs, **overrides)

    def report_run(k, total, run, info):
        if on_event:
            on_event("run", {"index": k, "total": total, "controller": run.controller,
                             "point": sweep.points[run.point], **info,
                             "infeasible": [f for f, _ in run.infeasible]})

    t0 = time.perf_counter()
    df = run_sweep(sweep, on_run=report_run)
    wall = time.perf_counter() - t0
    summary = summarize(df, df.attrs.get("infeasible"))
    out = Path(df.attrs["path"])
    folder = Path(figures) if figures else out.parent
    from doa.estimator.jobs import estimate_options

    svg = estimate_options(table, path, sweep=True)["svg"]
    written = write_sweep_figures(df, folder, stem=sweep_stem(out), table=summary, svg=svg)
    return SweepOutcome(df, summary, tuple(written), wall)


JOB_KINDS["sweep"] = sweep_job


__all__ = ["Sweep", "Run", "SweepOutcome", "expand", "plan", "run_sweep", "read_sweep",
           "sweep_from_table", "sweep_job"]
