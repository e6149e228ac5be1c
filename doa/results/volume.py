"""Volumes of star-shaped domains with intervals that cover (docs/theory.md §13).

A domain that is star-shaped about the origin has volume ``V = V_n E[r(d)^n]`` for ``d`` uniform on the unit
sphere (``V_n`` the unit ball's volume).  ``sphere:K`` rays (:mod:`doa.estimator.rays`) are randomised
quasi-Monte Carlo: :data:`REPLICATES` independently scrambled Sobol' point sets, ray ``i`` in replicate
``i mod R``.  Each replicate's mean of ``r^n`` is an unbiased estimate of ``E[r^n]``; their spread gives a
Student-t interval over ``R - 1`` degrees of freedom.  Its standard error is the larger of the replicates'
and the plain Monte Carlo one (every ray taken as independent): with heavy-tailed ``r^n`` (spiky sets in
many dimensions) 16 replicate means estimate their own spread poorly and the replicate interval alone
under-covers (docs/theory.md §13).

Each ray knows its radius only up to a certified bracket ``[a, b]`` (:func:`ray_brackets`): the estimate from
the lower ends is below the true volume's estimate and the one from the upper ends above it, so

    ``[lower 97.5 % bound of V(a),  upper 97.5 % bound of V(b)]``

covers the volume with probability at least 95 %: it covers both the bisection bracket and the sampling of
directions.  The same holds for the ratio of two controllers' volumes on paired rays (:func:`volume_ratio`),
bounded below by ``V_f(a) / V_s(b)`` and above by ``V_f(b) / V_s(a)`` with a linearised (delta-method)
standard error across replicates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import gammaln, stdtrit

LEVEL = 0.95
REPLICATES = 16  # independently scrambled Sobol' sets of a sphere:K ray set (fewer when K < 32)
FEW_RAYS = 64  # a volume from fewer rays carries a note
DOMINANT = 0.25  # ... and one where a single ray holds more than this share of sum r^n
TARGET = 0.10  # the relative half-width for which the summary says how many rays it needs


def replicates(K: int) -> int:
    """Return the number of replicates of ``sphere:K``: :data:`REPLICATES`, down to ``max(1, K // 2)``."""
    return int(min(REPLICATES, max(1, K // 2)))


def replicate_of(ray: np.ndarray, K: int) -> np.ndarray:
    """Return the replicate of each ray of ``sphere:K`` (ray ``i``: point ``i // R`` of set ``i mod R``)."""
    return np.asarray(ray, dtype=np.int64) % replicates(K)


def log_unit_ball(n: int) -> float:
    """``log V_n``, the log-volume of the unit ball in ``R^n``."""
    return 0.5 * n * math.log(math.pi) - float(gammaln(0.5 * n + 1))


@dataclass(frozen=True)
class Volume:
    """A volume (or a ratio of volumes) with its covering interval and what it rests on."""

    value: float  # from the rays' lower ends r_lo (the certified radii)
    lo: float
    hi: float
    rays: int
    replicates: int
    sampling_half: float = np.nan  # relative half-width of the sampling part alone (lower ends)
    bracket_half: float = np.nan  # relative half-width the brackets alone leave
    rays_for_target: float = np.nan  # rays for a relative half-width of TARGET (NaN: more rays cannot do it)
    top_share: float = np.nan  # largest single ray's share of sum r_lo^n
    note: str = ""


def _t(R: int) -> float:
    """Two-sided 95 % Student-t quantile at one-sided level 97.5 % with ``R - 1`` degrees of freedom."""
    return float(stdtrit(R - 1, 0.5 + LEVEL / 2)) if R > 1 else np.inf


def _weights(logr: np.ndarray, n: int, c: float) -> np.ndarray:
    """``exp(n (log r - c))`` per ray (``r`` may be 0 or inf)."""
    with np.errstate(over="ignore", invalid="ignore"):
        return np.exp(n * (logr - c))


def _replicate_means(logr: np.ndarray, rep: np.ndarray, R: int, n: int, c: float) -> np.ndarray:
    """Per replicate ``mean(exp(n (log r - c)))``."""
    sums = np.bincount(rep, weights=_weights(logr, n, c), minlength=R)
    counts = np.bincount(rep, minlength=R)
    return sums / np.maximum(counts, 1)


def _se(means: np.ndarray, w: np.ndarray) -> float:
    """Return the standard error of the mean: the larger of the replicates' and the plain Monte Carlo one."""
    R, K = means.size, w.size
    rqmc = means.std(ddof=1) / math.sqrt(R) if R > 1 else np.inf
    iid = w.std(ddof=1) / math.sqrt(K) if K > 1 else np.inf
    return float(max(rqmc, iid))


def _log(r: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return np.log(np.asarray(r, dtype=float))


def _scale(*logs: np.ndarray) -> float:
    finite = np.concatenate([x[np.isfinite(x)] for x in logs])
    return float(finite.max()) if finite.size else 0.0


def _needed(K: int, sampling: float, bracket: float) -> float:
    if not np.isfinite(sampling) or bracket >= TARGET:
        return np.nan
    return float(math.ceil(K * (sampling / (TARGET - bracket)) ** 2)) if sampling > 0 else float(K)


def _notes(K: int, R: int, top: float) -> list[str]:
    notes = []
    if K < FEW_RAYS or R < 8:
        notes.append(f"few rays ({K} in {R} replicates)")
    if top > DOMINANT:
        notes.append(f"one ray holds {top:.0%} of the volume")
    return notes


def radial_volume(a: np.ndarray, b: np.ndarray, rep: np.ndarray, n: int, R: int | None = None) -> Volume:
    """Volume of a star-shaped set from certified radius brackets ``a <= r(d) <= b`` on RQMC directions.

    Parameters
    ----------
    a, b : (K,) lower and upper radius along each ray (``b`` may be inf)
    rep : (K,) replicate index of each ray (:func:`replicate_of`)
    n : dimension
    R : number of replicates (default ``rep.max() + 1``)
    """
    a, b, rep = np.asarray(a, float), np.asarray(b, float), np.asarray(rep, np.int64)
    K = a.size
    if K == 0:
        return Volume(np.nan, np.nan, np.nan, 0, 0)
    R = int(R if R is not None else rep.max() + 1)
    la, lb = _log(a), _log(b)
    base = log_unit_ball(n)
    t = _t(R)
    c = _scale(la, lb)
    ma = _replicate_means(la, rep, R, n, c)
    value = math.exp(base + n * c) * ma.mean()
    sa = _se(ma, _weights(la, n, c))
    lo = math.exp(base + n * c) * max(ma.mean() - t * sa, 0.0)
    if np.isinf(b).any():
        hi, hb_mean = np.inf, np.inf
    else:
        mb = _replicate_means(lb, rep, R, n, c)
        sb = _se(mb, _weights(lb, n, c))
        hi = math.exp(base + n * c) * (mb.mean() + t * sb)
        hb_mean = mb.mean()
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        w = np.exp(n * (la - c))
        top = float(w.max() / w.sum()) if w.sum() > 0 else np.nan
        sampling = t * sa / ma.mean() if ma.mean() > 0 else np.nan
        bracket = (hb_mean - ma.mean()) / (2 * ma.mean()) if ma.mean() > 0 else np.nan
    return Volume(value, lo, hi, K, R, sampling, bracket, _needed(K, sampling, bracket), top,
                  "; ".join(_notes(K, R, top)))


def volume_ratio(a_f, b_f, a_s, b_s, rep, n: int, R: int | None = None) -> Volume:
    """``vol(F) / vol(S)`` from paired rays: brackets ``[a_f, b_f]``, ``[a_s, b_s]`` on the same directions.

    The point estimate is ``sum a_f^n / sum a_s^n``; the interval runs from the lower 97.5 % bound of
    ``sum a_f^n / sum b_s^n`` to the upper 97.5 % bound of ``sum b_f^n / sum a_s^n`` (delta method across
    replicates: ``z_j = F_j - Q S_j``, ``se(Q) = sd(z) / (sqrt(R) mean(S))``).
    """
    a_f, b_f, a_s, b_s = (np.asarray(x, float) for x in (a_f, b_f, a_s, b_s))
    rep = np.asarray(rep, np.int64)
    K = a_f.size
    if K == 0:
        return Volume(np.nan, np.nan, np.nan, 0, 0)
    R = int(R if R is not None else rep.max() + 1)
    t = _t(R)
    logs = [_log(x) for x in (a_f, b_f, a_s, b_s)]
    c = _scale(*logs)
    wf_a, wf_b, ws_a, ws_b = (_weights(lx, n, c) for lx in logs)  # inf radii give inf weights

    def ratio(wf, ws):
        F = np.bincount(rep, weights=wf, minlength=R) / np.maximum(np.bincount(rep, minlength=R), 1)
        S = np.bincount(rep, weights=ws, minlength=R) / np.maximum(np.bincount(rep, minlength=R), 1)
        if not (np.isfinite(F).all() and np.isfinite(S).all()) or S.mean() <= 0:
            return np.nan, np.inf
        Q = F.mean() / S.mean()
        return Q, _se(F - Q * S, wf - Q * ws) / S.mean()

    value, se_value = ratio(wf_a, ws_a)
    q_lo, se_lo = ratio(wf_a, ws_b)
    q_hi, se_hi = ratio(wf_b, ws_a)
    lo = max(q_lo - t * se_lo, 0.0) if np.isfinite(q_lo) else 0.0
    hi = q_hi + t * se_hi if np.isfinite(q_hi) else np.inf
    sampling = t * se_value / value if value and np.isfinite(value) else np.nan
    bracket = (q_hi - q_lo) / (2 * value) if value and np.isfinite(value) and np.isfinite(q_hi) else np.nan
    with np.errstate(invalid="ignore", divide="ignore"):
        both = wf_a.sum() > 0 < ws_a.sum()
        top = float(max(wf_a.max() / wf_a.sum(), ws_a.max() / ws_a.sum())) if both else np.nan
    return Volume(value, lo, hi, K, R, sampling, bracket, _needed(K, sampling, bracket), top,
                  "; ".join(_notes(K, R, top)))


def ray_brackets(status: np.ndarray, r_lo: np.ndarray, r_hi: np.ndarray, r_ncr: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Certified bounds ``a <= r(d) <= b`` of each ray's radius from its status (docs/theory.md §13).

    ``ok`` / ``ok_simulated``: ``[r_lo, r_hi]``; ``capped``: ``[r_lo, inf)``; ``orbit_heuristic``: ``[r_lo,
    r_ncr]`` (its ``r_hi`` is not an upper bound); ``no_equilibrium``: ``[0, 0]``; anything else
    (``undecided``, ``not_star_shaped``, ``solver_failed``, ``no_certificate``): ``[0, r_ncr]``.  ``ok`` rays
    are taken as star-shaped (the check of docs/theory.md §7 passed), so their radial integral is ``r^n``.
    """
    st = np.asarray(status, dtype=object)
    r_lo, r_hi, r_ncr = (np.asarray(x, dtype=float) for x in (r_lo, r_hi, r_ncr))
    closed = np.isin(st, ("ok", "ok_simulated"))
    a = np.where(closed | np.isin(st, ("capped", "orbit_heuristic")), r_lo, 0.0)
    b = np.where(closed, r_hi, np.where(st == "capped", np.inf, np.where(st == "no_equilibrium", 0.0, r_ncr)))
    return a, np.maximum(a, b)


def replicate_ids(part, attrs: dict | None = None) -> tuple[np.ndarray, int]:
    """Replicate index of each sphere ray of the rows ``part`` and their count (docs/theory.md §13).

    Files that record ``ray_replicates`` (randomised QMC rays) use :func:`replicate_of`;
    older files (one scrambled Sobol' set) take every ray as its own replicate: the plain Monte Carlo
    interval, which ignores the QMC variance reduction (conservative for smooth radii).
    """
    attrs = part.attrs if attrs is None else attrs
    ray = part.ray.to_numpy(np.int64)
    spec = str((attrs.get("config") or {}).get("rays", ""))
    if attrs.get("ray_replicates") and spec.startswith("sphere:"):
        K = int(spec.split(":")[1])
        return replicate_of(ray, K), replicates(K)
    return np.arange(len(ray)), len(ray)
