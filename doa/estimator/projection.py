"""True 2-D projections of the domain: a support-function search over state-space rays (docs/theory.md §9).

For each output direction ``w`` (``angles`` of them, equally spaced in the output plane scaled by the
sampled points' extent) :func:`support_search` maximises ``h(d) = wᵀC₂ r_lo(d) d`` over unit directions
``d`` of the state space, where ``r_lo(d)`` is the certified lower end of
:func:`doa.estimator.bisection.search_ray` on the closed loop.  Every point ``r_lo(d) d`` it evaluates with
lower end ``terminal_set`` is a certified member of the domain; :func:`doa.results.support.projection_summary`
takes their hull (the inner estimate) and the NCR bound's exact projection (the outer bound).

**The search** (what is certified: each point; what is not: that the best point maximises ``h``):

1. starts, best first: the estimate's own sampled rays (the certified point with the largest ``wᵀy``, no
   run), the ray through the NCR bound's LP maximiser of ``wᵀC₂ x`` (the domain's boundary often touches
   the NCR's: one search), the minimum-norm direction ``C₂⁺ w`` (one search);
2. a compass (pattern) search on the sphere from the best start: rotate ``d`` by the step ``s`` towards the
   tangent part of ``C₂ᵀw``, then towards ``±`` each vector of an orthonormal tangent basis; the first move
   that raises ``h`` is taken (and the pass restarts); a pass without one halves ``s`` (from
   :data:`STEP0` down to :data:`STEP_MIN` radians), until ``evals`` searches are spent.  Each move's search is
   warm-started at the current radius (``r_guess``: fewer runs, the same bracket).  It needs no gradient
   (``r_lo`` is a bisection's lower end, piecewise constant at the tolerance), ignores the kinks where the
   boundary's exit face changes, and never loses the best point found.

**Cost**: ``angles × (evals + 2)`` ray searches per (fault, controller), each a few closed-loop runs
(``projection_sims`` in the summary counts them; the box plant of the tests: 16 × 26 searches, ~5 runs
each), plus at most :data:`doa.results.support.MAX_EDGES` small LPs for the NCR polygon.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from doa.core.outcomes import BY_TERMINAL
from doa.estimator.bisection import search_ray
from doa.estimator.worker import closed_loop
from doa.results.support import lp_max, member, ncr_rows, polytope_projection

ANGLES = 16  # output directions of a projection (default)
STEP0 = 0.5  # first rotation of the compass search, radians
STEP_MIN = 1 / 64  # ... halved down to this
MIN_PARALLEL = 400  # ray searches below which no process pool is started (its start costs seconds)


def check_angles(angles, where: str = "projection") -> None:
    """Refuse a number of output directions outside 3..360 (one-line error)."""
    from doa.core.errors import JobError

    if not isinstance(angles, int) or isinstance(angles, bool) or not 3 <= angles <= 360:
        raise JobError(f"{where}: got {angles!r}, expected a number of output directions in 3..360")


def default_evals(n: int) -> int:
    """Return the compass search's budget per output direction: ``4 n`` (two passes of ``2(n-1)+1`` moves)."""
    return 4 * n


def _loop(est, fault: str, controller: str):
    cfg = est.config
    return closed_loop(est.plant, fault, controller, est.params_for(controller), cfg.max_steps,
                       believed=cfg.believed, detection_delay=cfg.detection_delay, rates=cfg.rates,
                       **est.robust)


def _rotate(d: np.ndarray, t: np.ndarray, s: float) -> np.ndarray:
    out = math.cos(s) * d + math.sin(s) * t
    return out / np.linalg.norm(out)


def _tangent(d: np.ndarray) -> np.ndarray:
    """Orthonormal basis (columns) of the tangent space of the sphere at ``d``."""
    q, _ = np.linalg.qr(np.column_stack([d, np.eye(d.size)]))
    return q[:, 1:d.size]


def support_search(loop, C2: np.ndarray, w: np.ndarray, starts: list, tol: float, r_cap: float,
                   evals: int) -> tuple[list[dict], bool]:
    """Maximise ``wᵀC₂ r_lo(d) d`` over unit ``d``; return every search made and whether it settled.

    The searches returned include the sampled start.  The search settled when, after its last improvement,
    a whole pass of moves found no better point (locally best at that step), or its step fell below
    :data:`STEP_MIN`.

    ``starts``: ``(d, r_lo or None, source, row)``; a known ``r_lo`` (a sampled ray, certified; ``row``: its
    status, decided_by, r_hi, r_ncr) costs no run.
    Each returned record holds ``d``, the :class:`~doa.estimator.bisection.RayResult` (None for a sampled
    start), ``r_lo``, ``value`` (``-inf`` when the point is not certified) and ``source``.
    """
    c = C2.T @ w
    made: list[dict] = []

    def value(d, r_lo, lower):
        return r_lo * float(c @ d) if (lower == BY_TERMINAL and r_lo > 0) else -np.inf

    def run(d, source, guess=None):
        res = search_ray(loop, d, tol=tol, r_cap=r_cap, r_guess=guess)
        rec = {"d": d, "res": res, "r_lo": res.r_lo, "value": value(d, res.r_lo, res.lower_by),
               "source": source}
        made.append(rec)
        return rec

    best = None
    for d, r_lo, source, row in starts:
        rec = ({"d": d, "res": None, "r_lo": r_lo, "value": r_lo * float(c @ d), "source": source, "row": row}
               if r_lo is not None else run(d, source))
        if r_lo is not None:
            made.append(rec)
        if best is None or rec["value"] > best["value"]:
            best = rec
    spent = sum(r["res"] is not None for r in made)
    budget = spent + evals
    s = STEP0
    stalled = False  # a whole pass at some step found no better point since the last improvement
    while s >= STEP_MIN and spent < budget and best is not None and np.isfinite(best["value"]):
        d = best["d"]
        g = c - (c @ d) * d
        moves = ([g / np.linalg.norm(g)] if np.linalg.norm(g) > 1e-12 else [])
        T = _tangent(d)
        moves += [sgn * T[:, k] for k in range(T.shape[1]) for sgn in (1.0, -1.0)]
        improved = whole = False
        for i, t in enumerate(moves):
            if spent >= budget:
                break
            rec = run(_rotate(d, t, s), "search", guess=best["r_lo"] if best["r_lo"] > 0 else None)
            spent += 1
            if rec["value"] > best["value"] * (1 + 1e-9) + 1e-300:
                best, improved = rec, True
                break
            whole = i == len(moves) - 1
        stalled = (stalled or whole) and not improved
        if not improved:
            s /= 2
    if best is not None:
        best["best"] = True
    return made, bool(stalled or s < STEP_MIN)


def _directions(k: int, scale: np.ndarray) -> np.ndarray:
    """``k`` output directions equally spaced in the plane scaled by ``scale`` (unit vectors in y)."""
    th = 2 * math.pi * np.arange(k) / k
    w = np.column_stack([np.cos(th) / scale[0], np.sin(th) / scale[1]])
    return w / np.linalg.norm(w, axis=1, keepdims=True)


def _sampled(rays: pd.DataFrame | None, fault: str, ctl: str, n: int):
    """Return the estimate's certified, uncapped rays of (fault, controller): directions, radii, rows."""
    if rays is None or not len(rays):
        return np.zeros((0, n)), np.zeros(0), []
    sub = rays[(rays.fault == fault) & (rays.controller == ctl)]
    sub = sub[member(sub.decided_by, sub.r_lo) & (sub.status != "capped").to_numpy()]
    info = sub[["status", "decided_by", "r_hi", "r_ncr"]].to_dict("records")
    return sub[[f"d_{i}" for i in range(n)]].to_numpy(float), sub.r_lo.to_numpy(float), info


STARTS = ("sampled", "ncr_maximiser", "min_norm")


def _pair_rows(est, fault: str, ctl: str, rays, C2, outputs, angles: int, evals: int,
               use: tuple = STARTS) -> list[dict]:
    """Every row of one (fault, controller): the searches of each direction and the NCR polygon's vertices."""
    loop = _loop(est, fault, ctl)
    n = est.plant.n
    D, R, info = _sampled(rays, fault, ctl, n)
    Y = (C2 @ (D * R[:, None]).T).T if len(D) else np.zeros((0, 2))
    W, lo, hi = ncr_rows(loop.ncr)
    verts = polytope_projection(W, lo, hi, C2)
    ext = (np.abs(Y).max(axis=0) if len(Y)
           else (np.abs(verts).max(axis=0) if verts is not None else np.ones(2)))
    scale = np.where(ext > 0, ext, 1.0)
    rows = []
    cfg = est.config
    for k, w in enumerate(_directions(angles, scale)):
        starts = []
        if len(Y) and "sampled" in use:
            b = int(np.argmax(Y @ w))
            starts.append((D[b], float(R[b]), "sampled", info[b]))
        if verts is not None and "ncr_maximiser" in use:
            x = lp_max(np.vstack([W, -W]), np.concatenate([hi, -lo]), C2.T @ w)
            if x is not None and np.linalg.norm(x) > 0:
                starts.append((x / np.linalg.norm(x), None, "ncr_maximiser", None))
        if "min_norm" in use or not starts:
            mn = np.linalg.pinv(C2) @ w
            starts.append((mn / np.linalg.norm(mn), None, "min_norm", None))
        made, converged = support_search(loop, C2, w, starts, cfg.tol, cfg.r_cap, evals)
        for rec in made:
            res, d, src = rec["res"], rec["d"], rec.get("row") or {}
            y = C2 @ (rec["r_lo"] * d)
            row = {"fault": fault, "controller": ctl, "kind": "member", "angle": k,
                   "theta": math.atan2(w[1] * scale[1], w[0] * scale[0]), "y_a": y[0], "y_b": y[1],
                   "r_lo": rec["r_lo"], "r_hi": res.r_hi if res else src["r_hi"],
                   "r_ncr": res.r_ncr if res else src["r_ncr"],
                   "status": res.status if res else src["status"],
                   "decided_by": res.decided_by if res else src["decided_by"],
                   "source": rec["source"], "best": bool(rec.get("best", False)), "converged": converged,
                   "n_sims": res.n_sims if res else 0}
            row.update({f"d_{i}": float(v) for i, v in enumerate(d)})
            rows.append(row)
    for v in (verts if verts is not None else []):
        rows.append({"fault": fault, "controller": ctl, "kind": "ncr_vertex", "angle": -1, "theta": np.nan,
                     "y_a": v[0], "y_b": v[1], "r_lo": np.nan, "r_hi": np.nan, "r_ncr": np.nan, "status": "",
                     "decided_by": "", "source": "ncr", "best": False, "converged": True, "n_sims": 0})
    return rows


def project(est, rays: pd.DataFrame | None = None, angles: int = ANGLES, evals: int | None = None,
            jobs: int = 1, starts: tuple = STARTS) -> pd.DataFrame:
    """Return an estimate's support-search table (one row per search made, plus the NCR polygon's vertices).

    ``est``: a :class:`~doa.estimator.config.ResolvedEstimate` (its plant, faults, controllers, tolerance,
    closed-loop options and output plane); ``rays``: its results rows (sampled starts; optional);
    ``evals``: compass-search budget per direction (default :func:`default_evals`); ``jobs``: processes
    (one task per (fault, controller), only from :data:`MIN_PARALLEL` searches on); ``starts``: which of
    :data:`STARTS` seed each search (the tests switch the NCR maximiser off to test the compass search
    alone).  Columns: ``fault, controller, kind, angle, theta, y_a, y_b, r_lo, r_hi, r_ncr, status,
    decided_by, source, best, converged, n_sims, d_0..d_{n-1}`` (``y_a``, ``y_b``: the plane's outputs,
    stored units; ``converged``: the direction's search settled before its budget ran out,
    :func:`support_search`).
    """
    check_angles(angles)
    outputs = tuple(est.config.outputs)
    C2 = np.asarray(est.plant.C, float)[list(outputs)]
    evals = default_evals(est.plant.n) if evals is None else int(evals)
    pairs = [(f, c) for f in est.faults for c in est.controllers]
    if jobs > 1 and len(pairs) > 1 and len(pairs) * angles * (evals + 2) >= MIN_PARALLEL:
        from joblib import Parallel, delayed

        parts = Parallel(n_jobs=min(jobs, len(pairs)))(
            delayed(_pair_rows)(est, f, c, rays, C2, outputs, angles, evals, starts) for f, c in pairs)
    else:
        parts = [_pair_rows(est, f, c, rays, C2, outputs, angles, evals, starts) for f, c in pairs]
    out = pd.DataFrame([r for p in parts for r in p])
    out.attrs.update(outputs=list(outputs), angles=angles, evals=evals)
    return out


def project_estimate(config, df: pd.DataFrame, angles: int = ANGLES, evals: int | None = None,
                     path=None) -> pd.DataFrame:
    """Return the support-search table of the estimate ``df`` of ``config``, stored beside its results file.

    Reused when the file beside it was written for the same configuration, angles and budget
    (:func:`doa.results.support.read_projection`); otherwise computed (``config.jobs`` processes) and written.
    ``path``: the results file (default: ``df.attrs["path"]``, else the configuration's output path).
    """
    from doa.estimator.config import resolve
    from doa.results.support import read_projection, write_projection

    path = path or df.attrs.get("path") or config.out_path()
    digest = df.attrs["config_hash"]
    est = resolve(config)
    evals = default_evals(est.plant.n) if evals is None else int(evals)
    old = read_projection(path, digest)
    if old is not None and old.attrs.get("angles") == angles and old.attrs.get("evals") == evals:
        return old
    points = project(est, df, angles=angles, evals=evals, jobs=est.jobs)
    write_projection(points, path, digest)
    return read_projection(path, digest)
