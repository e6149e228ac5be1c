"""Size of a domain from its rays, with uncertainty (data in, numbers out; nothing here simulates).

* :func:`radial_volume` — volume of a star-shaped set from its radial function over quasi-uniform
  directions: ``V = V_n mean(r^n)`` (``V_n`` the unit-ball volume), in log space (``n = 14`` overflows
  nothing), with a bootstrap confidence interval over the rays.
* :func:`volume_ratio` — ``mean(r_a^n) / mean(r_b^n)`` on the same rays (paired bootstrap): FCA-MPC over
  standard MPC, or a domain over its NCR bound.
* :func:`shoelace` — area of a polygon through ordered points (grid rays: the projected boundary).
* :func:`fraction_greater` — fraction of paired rays where one radius exceeds the other, Wilson interval.
* :func:`summarize` — all of these per group of a results DataFrame (sweep parameters, fault, controller):
  the one summary of an estimate or a sweep, printed by ``doa estimate``, ``doa run`` and ``doa summarize``,
  written beside the figures of ``doa plot`` and quoted by the report.  Its columns
  (:data:`METRIC_COLUMNS`) are documented once, in the README's "Sweeps and domain-size metrics" table;
  :data:`BRIEF_COLUMNS` is the subset printed after a run.

Base rays: with refined grid rays (``--refine``, :mod:`doa.estimator.refine`), which crowd where the boundary
is uncertain, the per-ray means, minima and fractions (``mean_r_over_ncr``, ``min_r_over_ncr``, ``frac_*``)
are taken over the K equally spaced base rays (``refine_round == 0``); areas go through every ray.  With
``strata`` rays (drawn at unequal rates per band) the means and fractions are design-weighted
(:func:`doa.results.stratified.design_mean`); the minimum is not: weights change how often a direction is
drawn, not its value, so the minimum over the rays needs none.

Inf and capped radii: a capped ray (no divergence up to ``r_cap``; its ``r_lo >= r_cap`` is only a lower
bound).  Volumes (sphere rays) take it as unbounded, ``r = inf``, as an NCR bound along a direction that
excites no anti-stable mode is: a set with an infinite radius has infinite volume, and a ratio is computed
over the rays where both radii are finite, with the number of rays left out reported (``n_inf``).  Areas
(grid rays): ``area`` goes through every ray's ``r_lo`` (a lower bound when a ray is capped,
``area_lower_bound``), ``area_common`` through the rays capped for no controller of that fault, and the
FCA/standard area ratio is taken on ``area_common``, so the controllers are compared on the same directions.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd
from scipy.special import gammaln, logsumexp, ndtri  # ndtri: scipy.stats.norm.ppf without scipy.stats

from doa.results import stratified as st
from doa.results.stratified import design_from_meta, stratified_ratio, stratified_volume
from doa.results.volume import radial_volume as rqmc_volume
from doa.results.volume import ray_brackets, replicate_ids
from doa.results.volume import volume_ratio as rqmc_ratio

N_BOOT = 2000  # bootstrap resamples
LEVEL = 0.95  # confidence level of every interval


@dataclass(frozen=True)
class Estimate:
    """A point estimate with a confidence interval ``[lo, hi]`` at level :data:`LEVEL`."""

    value: float
    lo: float
    hi: float
    n: int  # rays used
    n_inf: int = 0  # rays excluded because a radius is infinite


def log_unit_ball(n: int) -> float:
    """``log V_n``, the log-volume of the unit ball in ``R^n``: ``(n/2) log π − log Γ(n/2 + 1)``."""
    return 0.5 * n * math.log(math.pi) - float(gammaln(0.5 * n + 1))


def _log_mean_pow(logr: np.ndarray, n: int, axis=-1) -> np.ndarray:
    """``log mean(r^n)`` along ``axis`` from ``log r`` (log-sum-exp; r = 0 gives log r = -inf)."""
    return logsumexp(n * logr, axis=axis) - math.log(logr.shape[axis])


def _boot_log_ratio(la: np.ndarray, lb: np.ndarray | None, n: int, seed: int, n_boot: int) -> np.ndarray:
    """Bootstrap replicates of ``log mean(r_a^n) [- log mean(r_b^n)]``, rays resampled in pairs."""
    rng = np.random.default_rng(seed)
    out = []
    for start in range(0, n_boot, 100):  # chunks bound the memory to 100 K indices
        idx = rng.integers(0, la.size, size=(min(100, n_boot - start), la.size))
        rep = _log_mean_pow(la[idx], n)
        if lb is not None:
            rep = rep - _log_mean_pow(lb[idx], n)
        out.append(rep)
    return np.concatenate(out)


def _interval(samples: np.ndarray) -> tuple[float, float]:
    a = (1 - LEVEL) / 2
    return float(np.quantile(samples, a)), float(np.quantile(samples, 1 - a))


def _log(r: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return np.log(np.asarray(r, dtype=float))


def radial_volume(r: np.ndarray, n: int, seed: int = 0, n_boot: int = N_BOOT) -> Estimate:
    """Volume of the star-shaped set ``{t d : 0 <= t <= r(d)}`` from radii ``r`` on uniform directions.

    Parameters
    ----------
    r : (K,) radii along K directions spread uniformly over the unit sphere of ``R^n`` (``inf`` allowed)
    n : dimension of the space
    seed : seed of the bootstrap resampling

    Returns
    -------
    Estimate
        ``V_n mean(r^n)`` with a percentile-bootstrap interval over the rays; all ``inf`` when a radius is.
    """
    r = np.asarray(r, dtype=float)
    r = r[~np.isnan(r)]  # rays without a radial value (see :func:`radius`)
    if r.size == 0:
        return Estimate(np.nan, np.nan, np.nan, 0)
    if np.any(np.isinf(r)):
        return Estimate(np.inf, np.inf, np.inf, r.size, int(np.isinf(r).sum()))
    logr = _log(r)
    base = log_unit_ball(n)
    value = math.exp(base + float(_log_mean_pow(logr, n)))
    boot = np.exp(base + _boot_log_ratio(logr, None, n, seed, n_boot))
    return Estimate(value, *_interval(boot), r.size)


def volume_ratio(r_a: np.ndarray, r_b: np.ndarray, n: int, seed: int = 0, n_boot: int = N_BOOT) -> Estimate:
    """``vol(A) / vol(B) = mean(r_a^n) / mean(r_b^n)`` over the same rays, with a paired bootstrap interval.

    Rays where either radius is infinite are excluded (counted in ``n_inf``).
    """
    r_a, r_b = np.asarray(r_a, dtype=float), np.asarray(r_b, dtype=float)
    keep = np.isfinite(r_a) & np.isfinite(r_b)
    la, lb = _log(r_a[keep]), _log(r_b[keep])
    n_inf = int((~keep).sum())
    if la.size == 0 or np.all(np.isneginf(lb)):
        return Estimate(np.nan, np.nan, np.nan, int(la.size), n_inf)
    value = math.exp(float(_log_mean_pow(la, n) - _log_mean_pow(lb, n)))
    with np.errstate(invalid="ignore"):
        boot = np.exp(_boot_log_ratio(la, lb, n, seed, n_boot))
    boot = boot[np.isfinite(boot)]
    lo, hi = _interval(boot) if boot.size else (np.nan, np.nan)
    return Estimate(value, lo, hi, int(la.size), n_inf)


def wilson(k: int, n: int) -> tuple[float, float]:
    """Wilson score interval at level :data:`LEVEL` for ``k`` successes out of ``n``."""
    return st.wilson_score(k / n, n, float(ndtri(0.5 + LEVEL / 2))) if n else (np.nan, np.nan)


def fraction_greater(a: np.ndarray, b: np.ndarray, rel: float = 0.0) -> Estimate:
    """Fraction of pairs with ``a > b (1 + rel)``, with its Wilson interval (NaN pairs excluded)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    keep = ~(np.isnan(a) | np.isnan(b))
    k, n = int((a[keep] > b[keep] * (1 + rel)).sum()), int(keep.sum())
    return Estimate(k / n if n else np.nan, *wilson(k, n), n)


def shoelace(points: np.ndarray) -> float:
    """Area of the polygon through ``points`` (shape (q, 2)) in the given order (absolute value)."""
    x, y = points[:, 0], points[:, 1]
    return float(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


# ------------------------------------------------------------------------------------------- summary


def plane_outputs(df: pd.DataFrame) -> tuple[int, int]:
    """Return the output indices ``(i, j)`` of the plane the grid rays live in (the job's ``outputs``)."""
    out = (df.attrs.get("config") or {}).get("outputs", [0, 1])
    return int(out[0]), int(out[1])


def is_grid(part: pd.DataFrame) -> bool:
    """Whether the rows are grid rays (every ray has an angle ``theta`` in the output plane)."""
    return bool(np.isfinite(part.theta).all())


def polygon_area(part: pd.DataFrame, cols: list[str]) -> float:
    """Shoelace area through the points ``part[cols]`` of grid rays taken in the order of ``theta``.

    NaN with fewer than three rays or a non-finite point (an NCR bound point where ``r_ncr`` is inf).
    """
    pts = part[cols].to_numpy(float)
    if len(part) < 3 or not np.all(np.isfinite(pts)):
        return np.nan
    return shoelace(pts[np.argsort(part.theta.to_numpy())])


def sweep_params(df: pd.DataFrame) -> list[str]:
    """Names of the swept-parameter columns of a results frame (empty for a plain estimate)."""
    names = df.attrs.get("sweep_params")
    if isinstance(names, str):
        names = json.loads(names)
    return [c for c in (names or []) if c in df.columns]


def _kind(part: pd.DataFrame) -> str:
    cfg = part.attrs.get("config") or {}
    spec = str(cfg.get("rays", ""))
    if spec.startswith(("sphere", "strata")):
        return spec[:6]
    return "grid" if is_grid(part) else "directions"


# the columns of the summary after the group keys, in order (the README's metrics table documents each)
METRIC_COLUMNS = ["rays", "ok", "capped", "heuristic", "undecided", "other", "volume", "volume_lo",
                  "volume_hi",
                  "rays_for_10pct", "log10_volume", "vol_over_ncr",
                  "vol_over_ncr_lo",
                  "vol_over_ncr_hi", "n_inf_vol", "area", "area_lower_bound", "area_common", "area_over_ncr",
                  "projection_area", "projection_area_outer", "projection_points", "projection_searches",
                  "projection_sims", "projection_unconverged", "projection_capped",
                  "mean_r_over_ncr", "min_r_over_ncr", "n_inf_ncr", "fca_over_standard",
                  "fca_over_standard_lo", "fca_over_standard_hi", "n_inf_pair", "area_fca_over_standard",
                  "frac_fca_gt_standard", "frac_lo", "frac_hi", "frac_certified", "n_sims", "n_steps", "note"]
# printed after a run: the point estimates without their intervals, counts of left-out rays and costs
BRIEF_COLUMNS = ["rays", "ok", "capped", "heuristic", "undecided", "other", "volume", "log10_volume",
                 "vol_over_ncr",
                 "area", "area_common", "projection_area", "projection_area_outer",
                 "area_over_ncr", "fca_over_standard", "area_fca_over_standard", "mean_r_over_ncr",
                 "min_r_over_ncr", "frac_fca_gt_standard", "frac_certified", "note"]


RELIABLE = ("ok", "capped")  # statuses whose r_lo is a radius of a star-shaped domain along the ray


def radius(part: pd.DataFrame) -> np.ndarray:
    """Radii of the domain along the rays.

    ``r_lo``, ``inf`` where the ray was capped, NaN where the search ended ``not_star_shaped``,
    ``undecided`` or ``solver_failed`` (no radial value: left out of volumes, ratios and win fractions).
    """
    st = part.status.to_numpy()
    r = np.where(st == "capped", np.inf, part.r_lo.to_numpy(float))
    return np.where(np.isin(st, RELIABLE), r, np.nan)


def ncr_volume(part: pd.DataFrame) -> float:
    """Return the NCR volume of the rows' (fault, controller) from ``doa.ncr_volume`` (inf if none)."""
    vols = part.attrs.get("ncr_volume") or {}
    if isinstance(vols, str):
        vols = json.loads(vols)
    try:
        return float(vols[str(part.fault.iloc[0])][str(part.controller.iloc[0])])
    except (KeyError, TypeError, ValueError, IndexError):
        return np.inf


def _controller_metrics(part: pd.DataFrame, kind: str, n: int, outputs: tuple[int, int], seed: int,
                        bounded: np.ndarray) -> dict:
    finite = np.isfinite(part.r_ncr.to_numpy())
    base = finite & ((part.refine_round == 0).to_numpy() if "refine_round" in part else True)  # see base rays
    q = (part.r_lo[base] / part.r_ncr[base]).to_numpy()
    counts = part.status.value_counts()
    strata = design_from_meta(part.attrs) if kind == "strata" else None
    q_all = np.where(base, part.r_lo / part.r_ncr, np.nan)  # strata rays: design-weighted (see base rays)
    mean_q = st.design_mean(q_all, part.ray, strata)[0] if strata else float(q.mean()) if q.size else np.nan
    rec = {"rays": len(part), "ok": int(counts.get("ok", 0)), "capped": int(counts.get("capped", 0)),
           "heuristic": int(counts.get("orbit_heuristic", 0)), "undecided": int(counts.get("undecided", 0)),
           "other": ",".join(f"{s}:{c}" for s, c in counts.items() if s not in ("ok", "capped")),
           "mean_r_over_ncr": mean_q,
           "min_r_over_ncr": float(q.min()) if q.size else np.nan, "n_inf_ncr": int((~finite).sum()),
           "n_sims": int(part.n_sims.sum()) if "n_sims" in part else np.nan,
           "n_steps": int(part.n_steps.sum()) if "n_steps" in part else np.nan}
    if kind in ("sphere", "strata"):
        a, b = ray_brackets(part.status.to_numpy(), part.r_lo, part.r_hi, part.r_ncr)
        rep, R = replicate_ids(part)
        vol = stratified_volume(a, b, part.ray, strata, n) if strata else rqmc_volume(a, b, rep, n, R)
        v_ncr = ncr_volume(part)
        r_ncr = part.r_ncr.to_numpy(float)
        if not strata and np.isfinite(v_ncr) and np.isfinite(r_ncr).all():  # NCR radius: a control variate
            cv = rqmc_ratio(a, b, r_ncr, r_ncr, rep, n, R)
            note = "; ".join(x for x in ("NCR control variate", cv.note) if x)
            vol = replace(cv, value=v_ncr * cv.value, lo=v_ncr * cv.lo, hi=v_ncr * cv.hi, note=note)
        rec.update(volume=vol.value, volume_lo=vol.lo, volume_hi=vol.hi, rays_for_10pct=vol.rays_for_target,
                   note=vol.note or None)
        rec["log10_volume"] = math.log10(vol.value) if vol.value > 0 else -np.inf
        ratio = volume_ratio(radius(part), r_ncr, n, seed)
        if strata:  # bands: the ratio of the two stratified means (NaN when some r_ncr is inf)
            q = stratified_ratio(a, b, r_ncr, r_ncr, part.ray, strata, n)
            ratio = Estimate(q.value, q.lo, q.hi, q.rays, int((~np.isfinite(r_ncr)).sum()))
        rec.update(vol_over_ncr=ratio.value, vol_over_ncr_lo=ratio.lo, vol_over_ncr_hi=ratio.hi,
                   n_inf_vol=ratio.n_inf)
    elif kind == "grid":
        i, j = outputs
        rec["area"] = polygon_area(part, [f"y_{i}", f"y_{j}"])
        rec["area_lower_bound"] = bool((part.status == "capped").any())
        rec["area_common"] = polygon_area(part[part.ray.isin(bounded)], [f"y_{i}", f"y_{j}"])
        ncr = polygon_area(part, [f"yncr_{i}", f"yncr_{j}"])  # NaN when the NCR is unbounded along a ray
        rec["area_over_ncr"] = rec["area"] / ncr if ncr > 0 else np.nan
    return rec


def _comparison(fca: pd.DataFrame, std: pd.DataFrame, kind: str, n: int, outputs: tuple[int, int], seed: int,
                tol: float, bounded: np.ndarray) -> dict:
    pair = fca.merge(std, on="ray", suffixes=("_f", "_s"))
    rec = {}
    if kind == "grid":
        cols = [f"y_{outputs[0]}", f"y_{outputs[1]}"]
        a_f, a_s = (polygon_area(p[p.ray.isin(bounded)], cols) for p in (fca, std))
        rec["area_fca_over_standard"] = a_f / a_s if a_s > 0 else np.nan
        pair = pair[pair.refine_round_f == 0] if "refine_round_f" in pair else pair  # see base rays
    ok = pair.status_f.isin(RELIABLE).to_numpy() & pair.status_s.isin(RELIABLE).to_numpy()
    strata = design_from_meta(fca.attrs) if kind == "strata" else None
    if kind in ("sphere", "strata"):  # paired rays, each with its certified bracket (doa.results.volume)
        a_f, b_f = ray_brackets(pair.status_f.to_numpy(), pair.r_lo_f, pair.r_hi_f, pair.r_ncr_f)
        a_s, b_s = ray_brackets(pair.status_s.to_numpy(), pair.r_lo_s, pair.r_hi_s, pair.r_ncr_s)
        rep, R = replicate_ids(pair, fca.attrs)
        ratio = stratified_ratio(a_f, b_f, a_s, b_s, pair.ray, strata, n) if strata else \
            rqmc_ratio(a_f, b_f, a_s, b_s, rep, n, R)
        rec.update(fca_over_standard=ratio.value, fca_over_standard_lo=ratio.lo,
                   fca_over_standard_hi=ratio.hi,
                   n_inf_pair=int((~np.isfinite(b_f) | ~np.isfinite(b_s)).sum()))
    r_lo_f = np.where(ok, pair.r_lo_f.to_numpy(float), np.nan)  # pairs with a non-star ray are left out
    greater = (lambda a, b, rel=0.0: Estimate(*st.design_greater(a, b, pair.ray, strata, rel))) \
        if strata else fraction_greater  # strata rays: the design-weighted fraction (see base rays)
    frac = greater(r_lo_f, pair.r_lo_s.to_numpy(), rel=tol)
    cert = greater(r_lo_f, pair.r_hi_s.to_numpy())
    rec.update(frac_fca_gt_standard=frac.value, frac_lo=frac.lo, frac_hi=frac.hi, frac_certified=cert.value)
    return rec


def summarize(df: pd.DataFrame, infeasible: list[dict] | None = None, seed: int = 0,
              projection: pd.DataFrame | None = None) -> pd.DataFrame:
    """One row per (swept parameters..., fault, controller) with the metrics of :data:`METRIC_COLUMNS`.

    ``vol_*`` for sphere rays, ``area*`` for grid rays; the FCA-versus-standard columns sit on the
    ``fca`` row of each group (paired by ray).  ``frac_fca_gt_standard`` counts rays where FCA-MPC's
    ``r_lo`` exceeds standard MPC's by more than the bisection tolerance, ``frac_certified`` rays where
    FCA-MPC's ``r_lo`` exceeds standard MPC's ``r_hi`` (certain despite the brackets).  ``infeasible``
    entries (points whose fault cannot be realised) become rows with ``note`` set and no metrics.
    ``projection``: the support-search table of the estimate (:mod:`doa.estimator.projection`), whose
    ``projection_*`` columns (:func:`doa.results.support.projection_summary`) join each row.
    """
    params = sweep_params(df)
    if isinstance(infeasible, str):
        infeasible = json.loads(infeasible)
    cfg = df.attrs.get("config") or {}
    tol = float(cfg.get("tol", 1e-3))
    kind = _kind(df)
    n = sum(1 for c in df.columns if c.startswith("d_"))
    outputs = plane_outputs(df)
    keys = params + ["fault"]
    recs = []
    groups = df.groupby(keys, sort=False, dropna=False) if len(df) else []
    for gkey, grp in groups:
        gkey = gkey if isinstance(gkey, tuple) else (gkey,)
        by_ctl = {c: p.sort_values("ray") for c, p in grp.groupby("controller", sort=False)}
        bounded = np.setdiff1d(grp.ray.unique(), grp.ray[grp.status == "capped"].unique())
        for ctl, part in by_ctl.items():
            rec = dict(zip(keys, gkey, strict=True), controller=ctl)
            rec.update(_controller_metrics(part, kind, n, outputs, seed, bounded))
            if ctl == "fca" and "standard" in by_ctl:
                rec.update(_comparison(part, by_ctl["standard"], kind, n, outputs, seed, tol, bounded))
            recs.append(rec)
    for bad in infeasible or []:
        rec = {k: bad.get(k) for k in keys}
        rec.update(controller=bad.get("controller"), rays=0, note=f"infeasible: {bad.get('reason', '')}")
        recs.append(rec)
    out = pd.DataFrame(recs, columns=keys + ["controller"] + METRIC_COLUMNS)
    if projection is not None and len(projection) and not params:
        from doa.results.support import SUMMARY_COLUMNS, projection_summary

        proj = projection_summary(projection, df, outputs).set_index(["fault", "controller"])
        idx = pd.MultiIndex.from_frame(out[["fault", "controller"]])
        for c in SUMMARY_COLUMNS:
            out[c] = proj[c].reindex(idx).to_numpy()
    empty = [c for c in METRIC_COLUMNS if out[c].isna().all()]
    return out.drop(columns=empty)


def brief(table: pd.DataFrame) -> pd.DataFrame:
    """Select the columns of a :func:`summarize` table printed after a run: keys and :data:`BRIEF_COLUMNS`."""
    keys = [c for c in table.columns if c not in METRIC_COLUMNS]
    return table[keys + [c for c in BRIEF_COLUMNS if c in table.columns]]


def summary_records(table: pd.DataFrame) -> list[dict]:
    """JSON-ready records of a summary table: NaN as ``None``, infinities as ``"inf"``/``"-inf"``."""
    def clean(v):
        if isinstance(v, (float, np.floating)):
            return None if math.isnan(v) else (str(float(v)) if math.isinf(v) else float(v))
        return v.item() if isinstance(v, np.generic) else v

    return [{k: clean(v) for k, v in rec.items()} for rec in table.to_dict("records")]


def summarize_file(path) -> pd.DataFrame:
    """Read a results file (sweep or plain estimate) and return its :func:`summarize` table."""
    from doa.results.schema import read_results
    from doa.results.support import read_projection

    df = read_results(path)
    return summarize(df, df.attrs.get("infeasible"),
                     projection=read_projection(path, df.attrs.get("config_hash")))
