"""Bounded non-convergence: classify a closed-loop orbit that neither converged nor diverged.

A run that ends its step budget without a certificate is continued for a window of ``T`` steps
(:meth:`doa.loop.closedloop.ClosedLoop.classify`, states ``x_0..x_{T-1}`` none of which is certified, with the
terminal Lyapunov level ``V(x) = x'Px / γ > 1`` of :class:`~doa.loop.certificates.TerminalCertificate`):

* **recurrent** — the last state returns to within ``RECURRENCE_TOL |x|`` of the state ``p`` steps earlier
  and the whole last period repeats (``|x_{T-1-j} - x_{T-1-j-p}| <= tol |x|`` for ``j < p``, ``2p <= T``).
  The simulated loop is deterministic, so the orbit is (to that tolerance) a cycle of period ``p`` — an
  equilibrium other than the origin when ``p = 1`` — outside the terminal set: it never converges.
* **bounded band** (``band=True``) — no trend over the window: the Lyapunov level of the second half stays
  within the first half's range widened by ``BAND_TOL`` (no growth, no progress towards the terminal
  set): a bounded orbit such as a slow drift or a quasi-periodic oscillation.  Not a proof (it might still
  converge later), which is why it is only applied after the retry with the longer budget.

The outcomes are ``bounded`` (recurrence) and ``bounded_band`` (band).  Neither is a certificate: both are
tolerance tests on a finite window, and a loop with a closed-loop eigenvalue within about ``BAND_TOL / T``
(band) or ``RECURRENCE_TOL`` (recurrence) of 1 passes them while it still converges, only slowly (the
slow-mode plant of docs/theory.md §7: ``A = diag(1.2, 0.999999)``).  The search treats such a run as not in
the domain (it continues below it, so ``r_lo`` stays certified) and labels the ray's upper end with the test
that judged it (``decided_by`` ``cycle_test`` / ``band_test``); a ray whose upper end is one of them is
``orbit_heuristic``, never ``ok``.  Anything else stays ``undecided``.
"""

from __future__ import annotations

import numpy as np

from doa.core.outcomes import BOUNDED, BOUNDED_BAND, UNDECIDED

ORBIT_WINDOW = 512  # steps of the classifying continuation
RECURRENCE_TOL = 1e-9  # relative distance for a state to count as revisited
BAND_TOL = 1e-3  # relative widening of the first half's Lyapunov range for "no trend"


def period(X: np.ndarray, tol: float = RECURRENCE_TOL) -> int:
    """Smallest ``p`` such that the last ``p`` states repeat the ``p`` before them (0 if none)."""
    T = len(X)
    scale = max(float(np.abs(X[-1]).max()), 1e-300)
    dist = np.abs(X[-2::-1][: T // 2] - X[-1]).max(axis=1)  # dist[p-1] = |x_{T-1-p} - x_{T-1}|
    for p in np.flatnonzero(dist <= tol * scale) + 1:
        if 2 * p > T:
            break
        if np.abs(X[T - p:] - X[T - 2 * p: T - p]).max() <= tol * scale:
            return int(p)
    return 0


def classify_orbit(X: np.ndarray, V: np.ndarray, band: bool = True) -> str:
    """Classify uncertified states ``X`` (T, n) with Lyapunov levels ``V`` (T,).

    ``bounded`` (recurrent), ``bounded_band`` (trendless, with ``band``) or ``undecided``: heuristics.
    """
    if period(X):
        return BOUNDED
    if band:
        h = len(V) // 2
        v1, v2 = V[:h], V[h:]
        if v2.max() <= v1.max() * (1 + BAND_TOL) and v2.min() >= v1.min() * (1 - BAND_TOL):
            return BOUNDED_BAND
    return UNDECIDED
