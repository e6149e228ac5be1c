"""Validation of the estimator where an exact answer exists (docs/theory.md §12).

* :func:`radial_scan` — a dense scan along each ray: ``n_radii`` equally spaced radii up to ``r_ncr`` (or
  ``1.5 r_lo`` when no anti-stable mode bounds the ray), each simulated by :meth:`ClosedLoop.run`.  It says
  per ray whether the converging radii form an interval ``[0, r*)`` (the assumption of the bisection), the
  largest gap inside the converging set, and whether the bisection's bracket agrees with the scan's first
  failing radius.  :func:`scan_summary` reduces it to the fraction of non-interval rays and the worst ray.
* :func:`exact_ncr_radius` — the null-controllable region in closed form when the plant has exactly one
  anti-stable eigenvalue, real, and every other eigenvalue is stable: the region is then a slab
  ``lo < w'x < hi`` (docs/theory.md §4), computed here independently of :mod:`doa.loop.certificates` (left
  eigenvectors from scipy, the admissible set from its vertices).  :func:`ncr_check` compares it with the
  estimator's ``r_ncr`` and ``r_lo`` ray by ray.

Every function returns data (a DataFrame); nothing is printed.
"""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd
import scipy.linalg

from doa.core.errors import DoaError, FaultError
from doa.estimator.bisection import CAPPED, RETRY_BUDGET, search_ray
from doa.loop.closedloop import CONVERGED, DIVERGED, UNDECIDED, ClosedLoop
from doa.plant.model import Plant

N_RADII = 200  # radii per ray of a dense scan
UNBOUNDED_FACTOR = 1.5  # a ray without an NCR bound is scanned up to this multiple of the bisection's r_lo
ADMISSIBLE_SETS = ("attainable", "feasible")
PARALLEL_TOL = 1e-12  # a unit ray with |w'd| below this runs along the slab: radius inf

SCAN_COLUMNS = ("ray", "r_ncr", "r_max", "dr", "r_lo", "r_hi", "status", "n_conv", "n_diverged",
                "n_undecided", "n_failed", "interval", "r_first_fail", "r_last_conv", "gap", "gap_rel",
                "bracket_agrees", "r_lo_over_first_fail")


def _outcome(loop: ClosedLoop, x0: np.ndarray) -> str:
    """One run as the bisection does it: an undecided run is retried once with a longer budget."""
    out, _ = loop.run(x0)
    if out == UNDECIDED:
        out, _ = loop.run(x0, RETRY_BUDGET * loop.max_steps)
    return out


def scan_ray(loop: ClosedLoop, d: np.ndarray, n_radii: int = N_RADII, tol: float = 1e-3,
             r_cap: float = 1e6) -> dict:
    """Bisect ray ``d`` (:func:`~doa.estimator.bisection.search_ray`), then simulate ``n_radii`` radii on it.

    The radii are ``r_k = (k - 1/2) dr``, ``k = 1..n_radii``, ``dr = r_max / n_radii``, with ``r_max = r_ncr``
    (or ``1.5 r_lo`` when ``r_ncr`` is infinite): none lies on the NCR boundary itself, where rounding alone
    decides the outcome.  Undecided and failed runs count as not converging.

    Returns
    -------
    dict with the keys of :data:`SCAN_COLUMNS` (but ``ray``) and ``outcomes`` (the ``n_radii`` outcomes):

    * ``interval`` — every converging radius lies below every non-converging one;
    * ``r_first_fail`` — the smallest scanned radius that did not converge; ``r_ncr`` when every scanned
      radius converged and ``r_ncr`` is finite (no radius past it converges); NaN otherwise;
    * ``r_last_conv`` — the largest converging scanned radius below ``r_first_fail`` (0 if none);
    * ``gap`` — the widest run of non-converging radii followed by a converging one, in radius units
      (``gap_rel``: divided by ``r_max``; 0 on an interval ray);
    * ``bracket_agrees`` — the bisection's bracket ``[r_lo, r_hi]`` overlaps the scan's
      ``[r_last_conv, r_first_fail]`` (on an interval ray both contain the one boundary point); on a ray
      where the scan found no failure, the bisection's status is ``capped``.
    """
    d = np.asarray(d, dtype=float)
    if n_radii < 2:
        raise DoaError(f"n_radii: got {n_radii}, expected an integer >= 2")
    res = search_ray(loop, d, tol=tol, r_cap=r_cap)
    r_max = res.r_ncr if np.isfinite(res.r_ncr) else UNBOUNDED_FACTOR * res.r_lo
    if not r_max > 0:
        raise DoaError(f"ray {d.tolist()}: nothing to scan (r_ncr {res.r_ncr:.4g}, r_lo {res.r_lo:.4g})")
    dr = r_max / n_radii
    radii = dr * (np.arange(1, n_radii + 1) - 0.5)
    outcomes = [_outcome(loop, r * d) for r in radii]
    conv = np.array([o == CONVERGED for o in outcomes])
    fail_idx = np.flatnonzero(~conv)
    if fail_idx.size:
        r_ff = float(radii[fail_idx[0]])
        below = conv[: fail_idx[0]]
        r_lc = float(radii[np.flatnonzero(below)[-1]]) if below.any() else 0.0
        interval = not conv[fail_idx[0]:].any()
        agrees = bool(res.r_lo <= r_ff and res.r_hi >= r_lc)
    else:
        r_ff = float(res.r_ncr) if np.isfinite(res.r_ncr) else np.nan
        r_lc = float(radii[-1])
        interval = True
        agrees = bool(res.r_lo <= r_ff and res.r_hi >= r_lc) if np.isfinite(r_ff) else res.status == CAPPED
    gap = run = 0
    for c in conv:  # widest hole: consecutive failures closed by a convergence
        if c:
            gap, run = max(gap, run), 0
        else:
            run += 1
    return {"r_ncr": res.r_ncr, "r_max": r_max, "dr": dr, "r_lo": res.r_lo, "r_hi": res.r_hi,
            "status": res.status, "n_conv": int(conv.sum()),
            "n_diverged": sum(o == DIVERGED for o in outcomes),
            "n_undecided": sum(o == UNDECIDED for o in outcomes),
            "n_failed": sum(o not in (CONVERGED, DIVERGED, UNDECIDED) for o in outcomes),
            "interval": bool(interval), "r_first_fail": r_ff, "r_last_conv": r_lc,
            "gap": gap * dr, "gap_rel": gap / n_radii, "bracket_agrees": agrees,
            "r_lo_over_first_fail": res.r_lo / r_ff if np.isfinite(r_ff) else np.nan,
            "outcomes": outcomes}


def radial_scan(plant: Plant, fault: str, controller: str, D: np.ndarray, params: dict | None = None,
                n_radii: int = N_RADII, tol: float = 1e-3, max_steps: int = 2000, r_cap: float = 1e6,
                loop: ClosedLoop | None = None) -> pd.DataFrame:
    """Dense radial scan of rays ``D`` (shape (K, n), unit rows) for one (plant, fault, controller).

    One row per ray (columns :data:`SCAN_COLUMNS` plus ``plant, fault, controller`` and ``outcomes``, the
    list of per-radius outcomes); see :func:`scan_ray`.  ``loop`` reuses a built closed loop.
    """
    D = np.atleast_2d(np.asarray(D, dtype=float))
    if D.shape[1] != plant.n:
        raise DoaError(f"D: got directions of width {D.shape[1]}, expected {plant.n} (the plant's states)")
    if loop is None:
        loop = ClosedLoop(plant, fault, controller, params, max_steps)
    rows = []
    for i, d in enumerate(D):
        nd = np.linalg.norm(d)
        if not np.isfinite(nd) or nd == 0:
            raise DoaError(f"D: row {i} is {d.tolist()}, expected a finite non-zero direction")
        row = {"plant": plant.name, "fault": fault, "controller": controller, "ray": i}
        row.update(scan_ray(loop, d / nd, n_radii, tol, r_cap))
        rows.append(row)
    return pd.DataFrame(rows)


def scan_summary(scan: pd.DataFrame) -> pd.DataFrame:
    """Per (plant, fault, controller): rays, fraction of non-interval rays, the worst ray and its gap.

    Columns ``n_rays, frac_not_interval, worst_ray, largest_gap, largest_gap_rel, frac_bracket_agrees,
    n_undecided`` (the worst ray is the one with the widest gap; -1 when every ray is an interval).
    """
    out = []
    for key, g in scan.groupby(["plant", "fault", "controller"], sort=False):
        worst = g.loc[g.gap_rel.idxmax()]
        has_gap = bool(worst.gap_rel > 0)
        out.append(dict(zip(("plant", "fault", "controller"), key, strict=True),
                        n_rays=len(g), frac_not_interval=float((~g.interval).mean()),
                        worst_ray=int(worst.ray) if has_gap else -1,
                        largest_gap=float(worst.gap), largest_gap_rel=float(worst.gap_rel),
                        frac_bracket_agrees=float(g.bracket_agrees.mean()),
                        n_undecided=int(g.n_undecided.sum())))
    return pd.DataFrame(out)


# --------------------------------------------------------------------- the exact NCR of one real mode


def _single_antistable_mode(A: np.ndarray, name: str) -> tuple[float, np.ndarray]:
    """Return the one real anti-stable eigenvalue of ``A`` and its unit left eigenvector (else an error)."""
    lam, wl = scipy.linalg.eig(A, left=True, right=False)
    mags = np.abs(lam)
    unstable = np.flatnonzero(mags >= 1 - 1e-12)
    if unstable.size != 1 or abs(lam[unstable[0]].imag) > 1e-12 or mags[unstable[0]] <= 1 + 1e-12:
        raise DoaError(f"plant {name!r}: the exact NCR is known here only for one real anti-stable "
                       f"eigenvalue and every other one stable; eigenvalues with |λ| >= 1: "
                       f"{np.round(lam[unstable], 6).tolist()}")
    i = int(unstable[0])
    w = np.real(wl[:, i])
    return float(lam[i].real), w / np.linalg.norm(w)


def _admissible_vertices(plant: Plant, fault: str, admissible: str) -> np.ndarray:
    """Vertices (rows) of the admissible virtual controls: box corners mapped by B, or the feasible region.

    ``attainable``: ``{B_sa u + v_st}`` over the corners of the healthy actuators' box.  ``feasible``:
    ``{v : lo <= F (v - v_st) <= hi}`` with ``F`` the ``W_p``-weighted pseudo-inverse of ``B_sa``, its
    vertices by enumerating every choice of ``d`` active rows.
    """
    cond = plant.fault(fault)
    B = cond.B_eff(plant.B)
    lo, hi = cond.pinned()
    h = cond.healthy
    v_st = B[:, ~h] @ lo[~h]
    Bsa = B[:, h]
    if admissible == "attainable":
        corners = np.array(list(itertools.product(*zip(lo[h], hi[h], strict=True))))
        return corners @ Bsa.T + v_st
    if admissible != "feasible":
        raise DoaError(f"admissible: got {admissible!r}, expected one of {', '.join(ADMISSIBLE_SETS)}")
    W = plant.defaults.W_p[np.ix_(h, h)]
    WiBt = np.linalg.solve(W, Bsa.T)
    F = WiBt @ np.linalg.inv(Bsa @ WiBt)
    G = np.vstack([F, -F])  # G (v - v_st) <= g
    g = np.concatenate([hi[h], -lo[h]])
    dim = B.shape[0]
    verts = []
    for rows in itertools.combinations(range(G.shape[0]), dim):
        M = G[list(rows)]
        if abs(np.linalg.det(M)) < 1e-12:
            continue
        v = np.linalg.solve(M, g[list(rows)])
        if np.all(G @ v <= g + 1e-9 * (1 + np.abs(g))):
            verts.append(v + v_st)
    if not verts:
        raise FaultError(f"fault {fault!r}: the feasible region has no vertex (empty)")
    return np.array(verts)


def exact_ncr_radius(plant: Plant, fault: str, D: np.ndarray, admissible: str = "attainable") -> np.ndarray:
    """Radius along each ray of ``D`` (shape (K, n)) of the exact null-controllable region (a slab).

    With one real anti-stable eigenvalue ``λ`` (left eigenvector ``w``) and every other eigenvalue stable,
    the states the admissible virtual controls ``V`` can bring to the origin are exactly
    ``lo < w'x < hi`` (docs/theory.md §4), with ``g = w'B_v v`` over ``V`` in ``[g_min, g_max]`` and

    * ``λ > 1``: ``(lo, hi) = (-g_max, -g_min) / (λ - 1)``;
    * ``λ < -1``: ``(lo, hi) = (|λ| g_min - g_max, |λ| g_max - g_min) / (λ² - 1)``.

    ``admissible`` is ``attainable`` (every controller's bound: the actuators' box through ``B``) or
    ``feasible`` (FCA-MPC's: the feasible region of the pseudo-inverse allocator).  Returns ``inf`` on rays
    with ``|w'd| <= 1e-12`` (parallel to the slab up to rounding).
    """
    D = np.atleast_2d(np.asarray(D, dtype=float))
    lam, w = _single_antistable_mode(plant.A, plant.name)
    g = _admissible_vertices(plant, fault, admissible) @ (plant.Bv.T @ w)
    gmin, gmax = float(g.min()), float(g.max())
    if lam > 1:
        lo, hi = -gmax / (lam - 1), -gmin / (lam - 1)
    else:
        a = abs(lam)
        lo, hi = (a * gmin - gmax) / (lam**2 - 1), (a * gmax - gmin) / (lam**2 - 1)
    if not lo < 0 < hi:
        raise FaultError(f"fault {fault!r}: the origin is not inside the null-controllable slab "
                         f"({lo:.4g}, {hi:.4g}) of mode λ = {lam:.4g}")
    wd = D @ w
    with np.errstate(divide="ignore"):
        r = np.where(wd > PARALLEL_TOL, hi / wd, np.where(wd < -PARALLEL_TOL, lo / wd, np.inf))
    return r


def ncr_check(plant: Plant, fault: str, controller: str, D: np.ndarray, params: dict | None = None,
              tol: float = 1e-3, max_steps: int = 2000) -> pd.DataFrame:
    """Per ray: the estimator's ``r_ncr`` and ``r_lo`` beside the exact slab radii.

    Columns ``ray, r_lo, r_ncr, r_exact_own`` (the exact radius for the controller's own admissible set:
    ``feasible`` for a controller with a feasible-region polytope, ``fca``; ``attainable`` otherwise),
    ``r_exact_attainable`` (every controller's bound),
    ``ncr_rel_err`` (``|r_ncr - r_exact_own| / r_exact_own``) and ``r_lo_below`` (``r_lo <= r_exact_own``).
    """
    D = np.atleast_2d(np.asarray(D, dtype=float))
    loop = ClosedLoop(plant, fault, controller, params, max_steps)
    # a controller with a feasible-region polytope (FCA-MPC) is confined to it; the others to the box
    own = "feasible" if hasattr(loop.ctl, "region") else "attainable"
    r_own = exact_ncr_radius(plant, fault, D, own)
    r_att = exact_ncr_radius(plant, fault, D, "attainable")
    rows = []
    for i, d in enumerate(D):
        res = search_ray(loop, d, tol=tol)
        rel = abs(res.r_ncr - r_own[i]) / r_own[i] if np.isfinite(r_own[i]) else \
            (0.0 if not np.isfinite(res.r_ncr) else np.inf)
        rows.append({"plant": plant.name, "fault": fault, "controller": controller, "ray": i,
                     "r_lo": res.r_lo, "r_ncr": res.r_ncr, "r_exact_own": r_own[i],
                     "r_exact_attainable": r_att[i], "ncr_rel_err": rel,
                     "r_lo_below": bool(res.r_lo <= r_own[i])})
    return pd.DataFrame(rows)
