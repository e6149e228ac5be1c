"""Terminal ingredients of a stabilising MPC: the LQ terminal cost and the maximal admissible set of its law.

* :func:`lq_terminal` — ``P`` of the discrete algebraic Riccati equation of ``x+ = A x + B u`` with stage cost
  ``x'Qx x + u'R u`` and its gain ``u = K x`` (scipy.linalg.solve_discrete_are);
* :func:`maximal_admissible_set` — ``O_inf = {x : lo <= H A_K^t x <= hi for every t >= 0}`` of the autonomous
  loop ``x+ = A_K x`` (Gilbert & Tan 1991): the sets ``O_t`` (constraints for ``t' <= t``) shrink until
  every row of step ``t + 1`` is redundant in ``O_t``, which one LP per row decides (scipy.optimize.linprog,
  HiGHS); then ``O_t = O_inf``.  Rows found redundant on the way are never added, and a last pass drops the
  rows the later ones made redundant, so the returned H-polytope has no redundant row (to the LP tolerance).
"""

from __future__ import annotations

import numpy as np

from doa.core.errors import DoaError

REDUNDANT_TOL = 1e-9  # a row is redundant when its maximum over the others is within this of its bound
MAX_DETERMINATION = 2000  # Gilbert-Tan steps before giving up (the loop is too slow for a finite O_inf)
MEMO_SIZE = 32  # maximal admissible sets kept per process (a sweep builds the same controller at every point)
_MEMO: dict = {}


def lq_terminal(A: np.ndarray, B: np.ndarray, Qx: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(P, K)``: the stabilising DARE solution and the LQ gain ``u = K x`` (shapes (n, n), (p, n)).

    A pair ``(A, B)`` that is not stabilisable or ``(A, Qx)`` not detectable (e.g. an unstable mode no output
    weight sees) has no stabilising solution: one-line :class:`~doa.core.errors.DoaError`.
    """
    from scipy.linalg import solve_discrete_are

    try:
        P = solve_discrete_are(A, B, Qx, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise DoaError(f"no LQ terminal cost: the Riccati equation of (A, B, C'QC, R) has no stabilising "
                       f"solution ({str(exc).splitlines()[0]})") from None
    P = 0.5 * (P + P.T)
    K = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    rho = float(np.abs(np.linalg.eigvals(A + B @ K)).max())
    if not np.all(np.isfinite(P)) or rho >= 1.0:
        raise DoaError(f"no LQ terminal cost: the Riccati solution does not stabilise the plant (spectral "
                       f"radius of A + BK {rho:.6g}); an unstable mode is not seen by C'QC")
    return P, K


def _lp_max(a: np.ndarray, Hf: np.ndarray, hf: np.ndarray) -> float:
    """``max a'x`` over ``{Hf x <= hf}`` (``inf`` when unbounded)."""
    from scipy.optimize import linprog

    res = linprog(-a, A_ub=Hf, b_ub=hf, bounds=(None, None), method="highs")
    if res.status == 2:  # the sets here contain the origin: HiGHS's presolve says so of some unbounded LPs
        res = linprog(-a, A_ub=Hf, b_ub=hf, bounds=(None, None), method="highs", options={"presolve": False})
    if res.status == 3:  # unbounded
        return np.inf
    if res.status != 0:
        raise DoaError(f"maximal admissible set: the LP failed ({res.message})")
    return float(-res.fun)


def maximal_admissible_set(A_K: np.ndarray, H: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                           max_steps: int = MAX_DETERMINATION) -> tuple[np.ndarray, np.ndarray, int]:
    """``O_inf`` of ``x+ = A_K x`` under ``lo <= H x <= hi`` as ``{x : Hf x <= hf}`` (rows of unit norm).

    Parameters
    ----------
    A_K : (n, n) Schur; H : (q, n); lo, hi : (q,) with ``lo < 0 < hi`` (the origin interior)

    Returns ``(Hf, hf, t*)`` with ``t*`` the determination index (the constraints of steps ``0..t*``).
    Computed once per process for the same inputs (bit for bit): a sweep builds the same controller at
    every point of a disturbance or mismatch knob.
    """
    key = tuple(np.ascontiguousarray(a, dtype=float).tobytes() + str(np.shape(a)).encode()
                for a in (A_K, H, lo, hi)) + (int(max_steps),)
    if key in _MEMO:  # the same inputs give the same set: the arrays are returned as copies
        Hm, hm, t = _MEMO[key]
        return Hm.copy(), hm.copy(), t
    out = _maximal_admissible_set(A_K, H, lo, hi, max_steps)
    if len(_MEMO) >= MEMO_SIZE:
        _MEMO.pop(next(iter(_MEMO)))
    _MEMO[key] = (out[0].copy(), out[1].copy(), out[2])
    return out


def _maximal_admissible_set(A_K, H, lo, hi, max_steps):
    rho = float(np.abs(np.linalg.eigvals(A_K)).max())
    if rho >= 1.0:
        raise DoaError(f"maximal admissible set: the LQ loop is not stable (spectral radius {rho:.6g})")
    if np.any(lo >= 0) or np.any(hi <= 0):
        raise DoaError("maximal admissible set: the origin is not inside the constraints (a bound is 0)")
    rows = np.vstack([H, -H])
    bounds = np.concatenate([hi, -lo])
    keep = np.isfinite(bounds)
    rows, bounds = rows[keep], bounds[keep]
    Hf: list[np.ndarray] = []
    hf: list[float] = []
    Ht = rows.copy()
    for t in range(max_steps + 1):
        added = 0
        for a, b in zip(Ht, bounds, strict=True):
            norm = float(np.linalg.norm(a))
            if norm <= 1e-14 * (1.0 + abs(b)):
                continue  # the row vanished along the loop: met by every state (b > 0)
            a, b = a / norm, b / norm
            if Hf and _lp_max(a, np.array(Hf), np.array(hf)) <= b + REDUNDANT_TOL * (1.0 + abs(b)):
                continue
            Hf.append(a)
            hf.append(b)
            added += 1
        if added == 0:
            Hm, hm = _prune(np.array(Hf), np.array(hf))
            return Hm, hm, t
        Ht = Ht @ A_K
    raise DoaError(f"maximal admissible set: not determined after {max_steps} steps of the LQ loop (spectral "
                   f"radius {rho:.6g}); change the weights")


def _prune(Hf: np.ndarray, hf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop the rows that the other rows make redundant (one LP per row, against the rows kept so far)."""
    keep = np.ones(len(hf), dtype=bool)
    for i in range(len(hf)):
        keep[i] = False
        others = keep.copy()
        # bounded by the row itself shifted up by one: the maximum tells whether it cuts anything
        A = np.vstack([Hf[others], Hf[i]])
        b = np.concatenate([hf[others], [hf[i] + 1.0]])
        if _lp_max(Hf[i], A, b) > hf[i] + REDUNDANT_TOL * (1.0 + abs(hf[i])):
            keep[i] = True
    return Hf[keep], hf[keep]


__all__ = ["lq_terminal", "maximal_admissible_set"]
