"""Volumes and paired ratios from ``strata:K`` rays (:mod:`doa.estimator.strata`; docs/theory.md §13).

The sphere is cut into bands ``h`` of the NCR radius proxy with probabilities ``w_h``, estimated by the share
``ŵ_h`` of an independent pool of ``M`` uniform directions.  Band ``h`` holds ``p_h`` pilot rays and ``m_h``
stage-2 rays, each a uniform direction conditioned on the band; the stage-2 counts depend on the pilot.  With
``y = r^n`` per ray and a fixed ``λ = K_p / K`` (``K_p = Σ p_h``), the band estimate

    ``c_h = λ ȳ_1h + (1 - λ) ȳ_2h``

is unbiased for ``μ_h = E[y | h]``: ``ȳ_1h`` is, and given the pilot so is ``ȳ_2h`` (fresh directions,
``m_h >= p_h >= 4`` whatever the pilot says).  Pooling both stages into one mean would not be: ``m_h`` grows
with the pilot's spread, which is correlated with its mean.  ``Ŷ = Σ ŵ_h c_h`` is unbiased for ``E[y]``
(``ŵ`` is independent of the rays, ``E ŵ_h = w_h``) with

    ``Var Ŷ = Σ (w_h² + w_h (1 - w_h) / M) V_h + (Σ w_h μ_h² - E[y]²) / M``,
    ``V_h = σ_h² (λ² / p_h + (1 - λ)² / m_h)``,

estimated by plug-in (``σ_h²`` the band's sample variance over both stages); the Student-t quantile takes
the Welch-Satterthwaite degrees of freedom.  Brackets are handled as in :mod:`doa.results.volume`: the
interval runs from the lower 97.5 % bound of the estimate from the lower ends ``a`` to the upper one of
the estimate from the upper ends ``b`` (inf when some ``b`` is).  Ratios use ``z = y_f - Q y_s`` per ray.
Per-ray means and fractions (``mean_r_over_ncr``, ``frac_*``) are ratios of two such means
(:func:`design_mean`, :func:`design_fraction`); the fraction's interval is Wilson's at an effective size.
"""

from __future__ import annotations

import json
import math

import numpy as np
from scipy.special import stdtrit

from doa.results.volume import LEVEL, Volume, _needed, log_unit_ball

FEW_RAYS = 64  # a volume from fewer rays carries a note (as doa.results.volume.FEW_RAYS)
DOMINANT = 0.25  # ... and one where a single ray holds more than this share of the estimate


def design_from_meta(attrs: dict) -> dict | None:
    """Return the ``doa.ray_strata`` record of a results file (``pilot``, ``extra``, ``pool_counts``, ...)."""
    raw = attrs.get("ray_strata")
    if not raw:
        return None
    return json.loads(raw) if isinstance(raw, str) else dict(raw)


def layout(design: dict, ray: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Band and stage (1 or 2) of each ray id: the pilot's ids band after band, then stage 2's."""
    pilot = np.asarray(design["pilot"], np.int64)
    extra = np.asarray(design.get("extra") or [0] * len(pilot), np.int64)
    ends = np.concatenate([np.cumsum(pilot), pilot.sum() + np.cumsum(extra)])
    ray = np.asarray(ray, np.int64)
    j = np.searchsorted(ends, ray, side="right")
    H = len(pilot)
    return j % H, 1 + j // H


def _lam(design: dict) -> float:
    extra = design.get("extra")
    return 1.0 if not extra else sum(design["pilot"]) / (sum(design["pilot"]) + sum(extra))


def _band_stats(y: np.ndarray, band: np.ndarray, stage: np.ndarray, design: dict):
    """Per band: ``c_h``, ``V_h``, degrees of freedom, and each ray's weight in ``Ŷ``."""
    H = len(design["pilot"])
    lam = _lam(design)
    c, V, df = np.zeros(H), np.zeros(H), np.zeros(H)
    weight = np.zeros(y.size)
    for h in range(H):
        one, two = (band == h) & (stage == 1), (band == h) & (stage == 2)
        p, m = int(one.sum()), int(two.sum())
        if p == 0 and m == 0:
            c[h], V[h], df[h] = np.nan, np.inf, 1
            continue
        lh = lam if (p and m) else float(p > 0)
        c[h] = lh * (y[one].mean() if p else 0.0) + (1 - lh) * (y[two].mean() if m else 0.0)
        allh = y[one | two]
        var = allh.var(ddof=1) if allh.size > 1 else np.inf
        V[h] = var * ((lh**2 / p if p else 0.0) + ((1 - lh) ** 2 / m if m else 0.0))
        df[h] = max(allh.size - 1, 1)
        weight[one] = lh / max(p, 1)
        weight[two] = (1 - lh) / max(m, 1)
    return c, V, df, weight


def stratified_mean(y: np.ndarray, band: np.ndarray, stage: np.ndarray, design: dict):
    """``(Ŷ, se, degrees of freedom, per-ray share of Ŷ)`` of ``E[y]`` (module docstring)."""
    w = np.asarray(design["pool_counts"], float) / float(design["pool"])
    M = float(design["pool"])
    with np.errstate(invalid="ignore", over="ignore"):
        c, V, df, weight = _band_stats(y, band, stage, design)
        present = w > 0
        Y = float(np.sum(w[present] * c[present]))
        u = (w**2 + w * (1 - w) / M) * V
        u = u[present]
        between = max(float(np.sum(w[present] * c[present] ** 2)) - Y**2, 0.0) / M
        var = float(u.sum()) + between
        nu = var**2 / float(np.sum(u**2 / df[present])) if np.sum(u**2) > 0 else np.inf
        share = w[band] * weight * y / Y if Y > 0 else np.full(y.size, np.nan)
    return Y, math.sqrt(var) if np.isfinite(var) else np.inf, nu, share


def _t(nu: float) -> float:
    return float(stdtrit(max(nu, 1.0), 0.5 + LEVEL / 2)) if np.isfinite(nu) else 1.959963984540054


def _pow(r: np.ndarray, n: int, c: float) -> np.ndarray:
    with np.errstate(divide="ignore", over="ignore"):
        return np.exp(n * (np.log(np.asarray(r, float)) - c))


def _scale(*rs) -> float:
    with np.errstate(divide="ignore"):
        logs = np.concatenate([np.log(np.asarray(r, float)) for r in rs])
    finite = logs[np.isfinite(logs)]
    return float(finite.max()) if finite.size else 0.0


def _notes(K: int, top: float) -> str:
    notes = []
    if K < FEW_RAYS:
        notes.append(f"few rays ({K})")
    if top > DOMINANT:
        notes.append(f"one ray holds {top:.0%} of the volume")
    return "; ".join(notes)


def stratified_volume(a, b, ray, design: dict, n: int) -> Volume:
    """Volume of a star-shaped set from certified brackets ``a <= r <= b`` on ``strata`` rays."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    K = a.size
    if K == 0:
        return Volume(np.nan, np.nan, np.nan, 0, 0)
    band, stage = layout(design, ray)
    c = _scale(a, b)
    scale = math.exp(log_unit_ball(n) + n * c)
    Ya, sa, nua, share = stratified_mean(_pow(a, n, c), band, stage, design)
    ta = _t(nua)
    lo = scale * max(Ya - ta * sa, 0.0)
    if np.isinf(b).any():
        hi, Yb = np.inf, np.inf
    else:
        Yb, sb, nub, _ = stratified_mean(_pow(b, n, c), band, stage, design)
        hi = scale * (Yb + _t(nub) * sb)
    top = float(np.nanmax(share)) if np.isfinite(share).any() else np.nan
    with np.errstate(invalid="ignore", divide="ignore"):
        sampling = ta * sa / Ya if Ya > 0 else np.nan
        bracket = (Yb - Ya) / (2 * Ya) if Ya > 0 else np.nan
    return Volume(scale * Ya, lo, hi, K, len(design["pilot"]), sampling, bracket,
                  _needed(K, sampling, bracket), top, _notes(K, top))


def _ratio(yf, ys, band, stage, design):
    if not (np.isfinite(yf).all() and np.isfinite(ys).all()):
        return np.nan, np.inf, np.inf
    Yf = stratified_mean(yf, band, stage, design)[0]
    Ys = stratified_mean(ys, band, stage, design)[0]
    if not Ys > 0:
        return np.nan, np.inf, np.inf
    Q = Yf / Ys
    _, sz, nu, _ = stratified_mean(yf - Q * ys, band, stage, design)
    return Q, sz / Ys, nu


def stratified_ratio(a_f, b_f, a_s, b_s, ray, design: dict, n: int) -> Volume:
    """``vol(F) / vol(S)`` from paired ``strata`` rays with brackets ``[a_f, b_f]``, ``[a_s, b_s]``."""
    a_f, b_f, a_s, b_s = (np.asarray(x, float) for x in (a_f, b_f, a_s, b_s))
    K = a_f.size
    if K == 0:
        return Volume(np.nan, np.nan, np.nan, 0, 0)
    band, stage = layout(design, ray)
    c = _scale(a_f, b_f, a_s, b_s)
    yfa, yfb, ysa, ysb = (_pow(x, n, c) for x in (a_f, b_f, a_s, b_s))
    value, se, nu = _ratio(yfa, ysa, band, stage, design)
    q_lo, se_lo, nu_lo = _ratio(yfa, ysb, band, stage, design)
    q_hi, se_hi, nu_hi = _ratio(yfb, ysa, band, stage, design)
    lo = max(q_lo - _t(nu_lo) * se_lo, 0.0) if np.isfinite(q_lo) else 0.0
    hi = q_hi + _t(nu_hi) * se_hi if np.isfinite(q_hi) else np.inf
    ok = bool(value) and np.isfinite(value)
    sampling = _t(nu) * se / value if ok else np.nan
    bracket = (q_hi - q_lo) / (2 * value) if ok and np.isfinite(q_hi) else np.nan
    shares = [stratified_mean(y, band, stage, design)[3] for y in (yfa, ysa)]
    top = float(max(np.nanmax(s) if np.isfinite(s).any() else 0.0 for s in shares))
    return Volume(value, lo, hi, K, len(design["pilot"]), sampling, bracket, _needed(K, sampling, bracket),
                  top, _notes(K, top))


def wilson_score(p: float, n: float, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval for a proportion ``p`` from ``n`` (possibly effective, non-integer) trials."""
    if not n > 0 or not np.isfinite(p):
        return np.nan, np.nan
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(max(p * (1 - p), 0.0) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def design_mean(x, ray, design: dict) -> tuple[float, float, float, float]:
    """Design-weighted mean of per-ray values ``x`` over the rays where ``x`` is defined (NaN: left out).

    The ratio of two stratified means, ``Σ ŵ_h c_h(x 1_def) / Σ ŵ_h c_h(1_def)``: an estimate of
    ``E[x | defined]`` over uniform directions (docs/theory.md §13a), with both stages combined by ``λ`` as
    in :func:`stratified_mean`.  Returns ``(estimate, se, degrees of freedom, Kish effective n)``: the
    standard error linearised (``z = 1_def (x - estimate)``, weight pool included), the Kish ``n`` the
    inverse sum of the squared normalised ray weights ``1 / Σ ω_i²`` (``K`` for equal weights).
    """
    x = np.asarray(x, float)
    keep = ~np.isnan(x)
    if not keep.any():
        return np.nan, np.nan, np.nan, 0.0
    band, stage = layout(design, ray)
    D, _, _, omega = stratified_mean(keep.astype(float), band, stage, design)
    if not D > 0:
        return np.nan, np.nan, np.nan, 0.0
    m = stratified_mean(np.where(keep, x, 0.0), band, stage, design)[0] / D
    _, se, nu, _ = stratified_mean(np.where(keep, x - m, 0.0), band, stage, design)
    return float(m), se / D, nu, float(1.0 / np.sum(omega**2))


def design_fraction(hit, ray, design: dict) -> tuple[float, float, float, int]:
    """Design-weighted fraction of the rays with ``hit`` 1 (0: not, NaN: left out) and a 95 % interval.

    The interval is Wilson's at the effective size ``min(p(1 - p) / se², n_Kish)`` (Korn and Graubard's
    design-effect form, capped by the weights' own effective size: docs/theory.md §13a), with the Student-t
    quantile at the Welch-Satterthwaite degrees of freedom.  Returns ``(fraction, lo, hi, rays used)``.
    """
    hit = np.asarray(hit, float)
    p, se, nu, n_kish = design_mean(hit, ray, design)
    n_design = p * (1 - p) / se**2 if se > 0 else np.inf
    return p, *wilson_score(p, min(n_design, n_kish), _t(nu)), int((~np.isnan(hit)).sum())


def design_greater(a, b, ray, design: dict, rel: float = 0.0) -> tuple[float, float, float, int]:
    """:func:`design_fraction` of the pairs with ``a > b (1 + rel)`` (NaN pairs left out)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    hit = np.where(np.isnan(a) | np.isnan(b), np.nan, (a > b * (1 + rel)).astype(float))
    return design_fraction(hit, ray, design)


def neyman_scores(rows, design, n: int) -> np.ndarray:
    """``S_h``: per band the root sum over the job's targets of (pilot sd of y in h / estimate)².

    Targets: each (fault, controller)'s volume from the lower ends ``a`` and, where finite, the upper ends
    ``b``; each fault's FCA/standard difference ``y_f - Q y_s`` (lower ends), relative to ``Ŷ_s``.
    """
    from doa.results.volume import ray_brackets

    rec = design.record() if hasattr(design, "record") else design
    rec = {**rec, "extra": None}
    H = len(rec["pilot"])
    total = np.zeros(H)

    def add(y, band, stage, Y):
        if not (Y > 0 and np.isfinite(Y) and np.isfinite(y).all()):
            return
        for h in range(H):
            yh = y[band == h]
            if yh.size > 1:
                total[h] += (yh.std(ddof=1) / Y) ** 2

    per_fault = {}
    for (fault, ctl), part in rows.groupby(["fault", "controller"], sort=False):
        part = part.sort_values("ray")
        a, b = ray_brackets(part.status.to_numpy(), part.r_lo, part.r_hi, part.r_ncr)
        band, stage = layout(rec, part.ray.to_numpy())
        c = _scale(a, b)
        for r in (a, b):
            y = _pow(r, n, c)
            add(y, band, stage, stratified_mean(y, band, stage, rec)[0] if np.isfinite(y).all() else np.nan)
        per_fault.setdefault(fault, {})[ctl] = (part.ray.to_numpy(), a)
    for ctls in per_fault.values():
        if "fca" in ctls and "standard" in ctls and np.array_equal(ctls["fca"][0], ctls["standard"][0]):
            ray, af = ctls["fca"]
            as_ = ctls["standard"][1]
            band, stage = layout(rec, ray)
            c = _scale(af, as_)
            yf, ys = _pow(af, n, c), _pow(as_, n, c)
            Ys = stratified_mean(ys, band, stage, rec)[0]
            if Ys > 0:
                Q = stratified_mean(yf, band, stage, rec)[0] / Ys
                add(yf - Q * ys, band, stage, Ys)
    return np.sqrt(total)
