"""The x0 scale of a fixed fault: a domain of attraction along the ray of x0, read from the estimator.

For one condition, :func:`x0_rows` writes the direction of x0 to a small CSV beside the results
(``<out>.runs/x0-direction.csv``), runs :func:`doa.estimator.batch.estimate` along it for every estimable
controller (``<out>.runs/<scan>-<condition>-x0.parquet``, resumable like any estimate) and, with the scan's
``rays``, along those directions too (their scale is ``r / |x0|``: the same length as x0 in another
direction).  A controller the estimator refuses is recorded (``not_estimable`` with the reason, or
``infeasible`` when the origin is not admissible), or decided by simulation with the job's
``fallback = "simulated"``.
"""

from __future__ import annotations

import re
import time
from pathlib import Path

import numpy as np

from doa.core.errors import DoaError, FaultError
from doa.estimator.batch import EstimateConfig, ResolvedEstimate, estimate
from doa.estimator.config import resolve_checked
from doa.estimator.worker import closed_loop
from doa.margin.probes import NO_BELIEF, CertifiedProbe, bisect_row, factor2, refusal
from doa.margin.spec import Condition, MarginJob, Scan
from doa.margin.table import row_template
from doa.plant.faultparams import apply_fault_params


def slug(text: str) -> str:
    """Return a file-name-safe form of a label."""
    return re.sub(r"[^A-Za-z0-9.]+", "-", text).strip("-") or "x"


def condition_plant(job: MarginJob, cond: Condition):
    """Return the job's plant under ``cond`` (its fault parameters applied to its fault)."""
    return apply_fault_params(job.plant, cond.fault_params, (cond.fault,))


def controller_status(job: MarginJob, cond: Condition, controller: str, plant=None) -> tuple[str, str | None]:
    """``("ok", None)`` when the estimator can take this controller under ``cond``, else the reason.

    ``plant`` is the job's plant under ``cond`` (default: derived here); the loop built to find out stays in
    this process's loop cache, where the estimate and the probes of the condition find it.
    """
    plant = condition_plant(job, cond) if plant is None else plant
    try:
        closed_loop(plant, cond.fault, controller, {}, job.max_steps, **NO_BELIEF)
    except FaultError as exc:
        return "infeasible", str(exc)
    except DoaError as exc:  # no fixed admissible set / linear law, or no terminal set at this condition
        return refusal(controller), str(exc)
    return "ok", None


def _scaled(r: float, norm: float) -> float:
    return float(r) / norm


def x0_rows(job: MarginJob, scan: Scan, cond: Condition, out: Path) -> list[dict]:
    """Rows of an x0-scale scan for one condition: x0's ray per controller, then the extra rays."""
    runs = out.parent / f"{out.name}.runs"
    runs.mkdir(parents=True, exist_ok=True)
    norm = float(np.linalg.norm(job.x0))
    d0 = job.x0 / norm
    csv = runs / "x0-direction.csv"
    np.savetxt(csv, d0[None], delimiter=",", fmt="%.17g")
    plant = condition_plant(job, cond)  # derived once for the condition: the estimates and the probes use it
    status = {c: controller_status(job, cond, c, plant) for c in scan.controllers}
    ok = tuple(c for c in scan.controllers if status[c][0] == "ok")
    stem = f"{slug(scan.name)}-{slug(cond.label)}"
    base = dict(plant=job.raw["plant"], faults=(cond.fault,), controllers=ok, tol=scan.tol,
                max_steps=job.max_steps, fault_params=dict(cond.fault_params))
    rows = []
    est = None
    if ok:
        t0 = time.perf_counter()
        est = estimate(_resolved(EstimateConfig(**base, rays="file", directions=str(csv), jobs=1,
                                                out=str(runs / f"{stem}-x0.parquet")), plant))
        share = (time.perf_counter() - t0) / len(ok)
    for c in scan.controllers:
        if status[c][0] != "ok":
            if status[c][0] != "infeasible" and job.fallback == "simulated":
                row = bisect_row(job, scan, (cond, c), "largest")
                rows.append({**row, "direction": "x0", "d": d0.tolist()})
                continue
            row = row_template(scan, job.plant.name, cond.label, c, c, "largest")
            rows.append({**row, "status": status[c][0], "note": status[c][1],
                         "decided_by": decided(status[c][0]), "direction": "x0", "d": d0.tolist()})
            continue
        t0 = time.perf_counter()
        r = est[est.controller == c].iloc[0]
        lo, hi = _scaled(r.r_lo, norm), _scaled(r.r_hi, norm)
        probe = CertifiedProbe(job, scan, cond, c, plant)
        row = row_template(scan, job.plant.name, cond.label, c, c, "largest")
        row.update(threshold=lo, lo=lo, hi=hi, status=str(r.status), direction="x0", d=d0.tolist(),
                   decided_by=decided(r.status))
        row.update(factor2(scan, probe, probe.holds, lo, hi, "ok" if r.status == "ok" else str(r.status)))
        row.update(n_evals=int(r.n_sims) + len(probe.cache),
                   n_undecided=sum(v not in ("converged", "diverged") for v in probe.cache.values()),
                   wall_s=share + time.perf_counter() - t0)
        rows.append(row)
    if ok and scan.rays:
        rows += _ray_rows(job, scan, cond, base, plant, runs / f"{stem}-{slug(scan.rays)}.parquet", norm)
    return rows


def decided(status: str) -> str:
    """Return ``decided_by`` of a margin row from its estimate: ``certified`` only for an ``ok`` ray.

    Else ``uncertified (<status>)`` (a capped, heuristic, simulated or refused ray is no certified threshold).
    """
    return "certified" if str(status) == "ok" else f"uncertified ({status})"


def _resolved(cfg: EstimateConfig, plant) -> ResolvedEstimate:
    """Resolve an estimate of a condition on the condition's plant (validated once, loops from the cache)."""
    cfg.validate()
    return resolve_checked(cfg, plant)


def _ray_rows(job: MarginJob, scan: Scan, cond: Condition, base: dict, plant, path: Path,
              norm: float) -> list[dict]:
    """Rows along the scan's extra rays; ``fragile`` from the certified bracket (no verdict runs)."""
    df = estimate(_resolved(EstimateConfig(**base, rays=scan.rays, seed=scan.seed, outputs=scan.outputs,
                                           jobs=job.jobs, out=str(path)), plant))
    if scan.doa_figures:
        from doa.figures.domain import write_figures

        write_figures(df, Path(job.figures) if job.figures else path.parent.parent, stem=f"doa-{path.stem}",
                      plant=job.plant)
    n = job.plant.n
    p = scan.point
    rows = []
    for r in df.itertuples(index=False):
        lo, hi = _scaled(r.r_lo, norm), _scaled(r.r_hi, norm)
        label = f"{scan.rays}#{r.ray}"
        if np.isfinite(r.theta):
            label += f" θ={np.degrees(r.theta):.0f}°"
        row = row_template(scan, job.plant.name, cond.label, r.controller, r.controller, "largest")
        row.update(threshold=lo, lo=lo, hi=hi, status=str(r.status), direction=label,
                   decided_by=decided(r.status), fragile=bool(lo < 2 * p and hi > p / 2),
                   n_evals=int(r.n_sims), wall_s=float(r.wall_s),
                   d=[float(getattr(r, f"d_{i}")) for i in range(n)])
        rows.append(row)
    return rows
