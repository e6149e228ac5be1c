"""Consistency checks of stored rows: what every row of a results file must satisfy, whatever wrote it.

A results row is the outcome of one certified ray search (:func:`doa.estimator.bisection.search_ray`), so its
numbers are tied together: ``0 <= r_lo <= r_hi``, ``r_lo <= r_ncr (1 + EPS)``, a closed bracket for
``ok``, ``ok_simulated`` and ``not_star_shaped`` rows (``r_hi - r_lo <= tol r_hi``), ``r_hi = inf`` and
``r_lo >= r_cap`` for ``capped`` rows, ``r_lo = 0`` for the loops without a domain (``no_equilibrium``,
``no_certificate``), ``r_undecided`` and ``r_bounded`` NaN or positive radii, ``decided_by`` naming a known
lower and upper verdict (``ok`` only with ``terminal_set`` below and ``ncr_bound``/``ncr_exit`` above,
``orbit_heuristic`` only with an orbit test above), a unit direction
``d``, ``x = r_lo d``, and (when the output matrix is known) ``y = C x`` and ``yncr = r_ncr C d``.  A
file that breaks any of them was corrupted (or written by something else) and is never summarised.

Files written before the ``r_bounded`` column existed (:data:`LEGACY_FIXED`) are read with it as NaN, files
written before ``decided_by`` (:data:`PRE_DECIDED_FIXED`) with it empty (unknown).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from doa.core.errors import ResultsError
from doa.core.outcomes import (
    BY_BAND,
    BY_CYCLE,
    BY_TERMINAL,
    CAPPED,
    CERTIFIED_UPPER,
    LOWER_BY,
    NO_CERTIFICATE,
    NO_EQUILIBRIUM,
    NOT_STAR,
    OK,
    OK_SIMULATED,
    ORBIT_HEURISTIC,
    RAY_STATUSES,
    UPPER_BY,
)

EPS = 1e-9  # relative slack of the inequalities (the numbers are stored exactly; this only absorbs rounding)
FIXED = ("plant", "fault", "controller", "ray", "theta", "r_lo", "r_hi", "r_ncr", "status", "n_sims",
         "n_steps", "n_bisect", "wall_s", "r_undecided", "r_bounded", "decided_by")
PRE_DECIDED_FIXED = FIXED[:-1]  # before decided_by
LEGACY_FIXED = FIXED[:-2]  # before r_bounded
BELIEF = ("believed", "detection_delay")  # after yncr_*, in estimate files since the belief columns


def expected_columns(names: list[str], extra: list[str] | None = None) -> tuple[int, int, list[str]]:
    """Return the state and output counts and the fixed columns of a file whose columns are the declared ones.

    The columns must be exactly the fixed ones (or :data:`PRE_DECIDED_FIXED`, :data:`LEGACY_FIXED`), ``d_*``,
    ``x_*``, ``y_*``,
    ``yncr_*``, then optionally :data:`BELIEF`, then ``extra`` (a sweep's parameters).
    """
    names = list(names)
    n = sum(1 for c in names if c.startswith("d_"))
    k = sum(1 for c in names if c.startswith("yncr_"))
    fixed = list(FIXED if "decided_by" in names
                 else PRE_DECIDED_FIXED if "r_bounded" in names else LEGACY_FIXED)
    body = [*fixed, *(f"d_{i}" for i in range(n)), *(f"x_{i}" for i in range(n)),
            *(f"y_{i}" for i in range(k)), *(f"yncr_{i}" for i in range(k))]
    extra = list(extra or [])
    tails = (extra, [*BELIEF, *(e for e in extra if e not in BELIEF)])  # a swept belief is the belief column
    if not any(names == body + tail for tail in tails):
        want = body + (tails[1] if "believed" in names else tails[0])
        first = next(i for i in range(max(len(names), len(want)) + 1)
                     if i >= len(names) or i >= len(want) or names[i] != want[i])
        bad = names[first] if first < len(names) else None
        raise ResultsError(f"columns differ from the results schema (first difference at {bad!r})")
    return n, k, fixed


def _block(df: pd.DataFrame, prefix: str, count: int) -> np.ndarray:
    return df[[f"{prefix}{i}" for i in range(count)]].to_numpy(float) if count else np.zeros((len(df), 0))


def row_problems(df: pd.DataFrame, n: int, k: int, tol: float | None = None, r_cap: float | None = None,
                 C: np.ndarray | None = None) -> pd.Series:
    """For each row, the first violated rule (empty string when the row is consistent)."""
    r_lo, r_hi, r_ncr = (df[c].to_numpy(float) for c in ("r_lo", "r_hi", "r_ncr"))
    r_und, theta, wall = (df[c].to_numpy(float) for c in ("r_undecided", "theta", "wall_s"))
    status = df["status"].astype(object).to_numpy()
    r_bnd = df["r_bounded"].to_numpy(float) if "r_bounded" in df else np.full(len(df), np.nan)
    bracketed = np.isin(status, (OK, OK_SIMULATED, NOT_STAR, ORBIT_HEURISTIC))
    by = df["decided_by"].fillna("").astype(str) if "decided_by" in df else pd.Series("", index=df.index)
    sides = by.str.partition("/")
    lower, upper = sides[0].to_numpy(object), sides[2].to_numpy(object)
    known = by.to_numpy(object) == ""  # a file written before the column: nothing to check
    bad_by = ~known & ~(np.isin(lower, LOWER_BY) & np.isin(upper, UPPER_BY) & (sides[1] == "/").to_numpy())
    ok_uncertified = (status == OK) & ~known & ~((lower == BY_TERMINAL) & np.isin(upper, CERTIFIED_UPPER))
    heuristic_wrong = (status == ORBIT_HEURISTIC) & ~np.isin(upper, (BY_CYCLE, BY_BAND))
    with np.errstate(invalid="ignore", over="ignore"):
        finite_ncr = np.isfinite(r_ncr)
        d, x = _block(df, "d_", n), _block(df, "x_", n)
        rd = r_lo[:, None] * d
        rules = [
            ("unknown status", ~np.isin(status, RAY_STATUSES)),
            ("key fields missing", df[["plant", "fault", "controller"]].isna().any(axis=1).to_numpy()
             | (df["ray"].to_numpy() < 0)),
            ("r_lo is not a finite radius >= 0", ~(np.isfinite(r_lo) & (r_lo >= 0))),
            ("r_lo > r_hi", ~(r_lo <= r_hi)),
            ("r_ncr is not a radius >= 0", ~(r_ncr >= 0)),
            ("r_lo > r_ncr", r_lo > r_ncr * (1 + EPS)),
            ("r_hi > r_ncr", finite_ncr & (r_hi > r_ncr * (1 + EPS))),
            ("bracket of an ok row is not closed",
             bracketed & ~(np.isfinite(r_hi) & (r_hi - r_lo <= (tol or 1.0) * r_hi * (1 + EPS) + 1e-300))),
            ("capped row with a finite r_hi or r_ncr",
             (status == CAPPED) & (np.isfinite(r_hi) | finite_ncr)),
            ("capped row below r_cap", (status == CAPPED) & (r_lo < (r_cap or 0) * (1 - EPS))),
            ("a loop without a domain has r_lo > 0",
             np.isin(status, (NO_EQUILIBRIUM, NO_CERTIFICATE)) & (r_lo > 0)),
            ("r_undecided is not NaN or a radius", ~np.isnan(r_und) & ~(np.isfinite(r_und) & (r_und > 0))),
            ("r_bounded is not NaN or a radius", ~np.isnan(r_bnd) & ~(np.isfinite(r_bnd) & (r_bnd > 0))),
            ("decided_by is not '<lower>/<upper>' of known verdicts", bad_by),
            ("an ok row's bracket is not certified at both ends", ok_uncertified),
            ("an orbit_heuristic row's upper end is not an orbit test", heuristic_wrong),
            ("counters out of range", (df["n_sims"].to_numpy() < 0) | (df["n_steps"].to_numpy() < 0)
             | (df["n_bisect"].to_numpy() < 0) | (df["n_bisect"].to_numpy() > df["n_sims"].to_numpy())),
            ("wall_s is not a finite time >= 0", ~(np.isfinite(wall) & (wall >= 0))),
            ("theta outside [0, 2 pi)", ~np.isnan(theta) & ~((theta >= 0) & (theta < 2 * np.pi * (1 + EPS)))),
            ("d is not a unit vector", ~(np.abs(np.linalg.norm(d, axis=1) - 1) <= EPS)),
            ("x is not r_lo d", ~np.all(np.abs(x - rd) <= 4e-16 * np.abs(rd), axis=1)),
        ]
        if C is not None and k:
            y, yncr = _block(df, "y_", k), _block(df, "yncr_", k)
            scale = np.abs(x) @ np.abs(C).T
            ncr_pt = np.where(finite_ncr[:, None], r_ncr[:, None] * d, 0.0)
            rules += [
                ("y is not C x", ~np.all(np.abs(y - x @ C.T) <= EPS * scale + 1e-300, axis=1)),
                ("yncr is not r_ncr C d",
                 np.where(finite_ncr,
                          ~np.all(np.abs(yncr - ncr_pt @ C.T) <= EPS * (np.abs(ncr_pt) @ np.abs(C).T)
                                  + 1e-300,
                                  axis=1),
                          ~np.all(np.isnan(yncr), axis=1))),
            ]
    out = np.full(len(df), "", dtype=object)
    for name, bad in reversed(rules):  # the first rule in the list wins
        out[np.asarray(bad, bool)] = name
    return pd.Series(out, index=df.index)


def check_rows(df: pd.DataFrame, where: str, n: int, k: int, **kw) -> None:
    """Raise a :class:`ResultsError` naming ``where`` and the first inconsistent row, if any."""
    problems = row_problems(df, n, k, **kw)
    bad = problems.to_numpy() != ""
    if bad.any():
        i = int(np.argmax(bad))
        raise ResultsError(f"{where}: row {i} is inconsistent: {problems.iloc[i]} "
                           f"({int(bad.sum())} bad rows in all)")
