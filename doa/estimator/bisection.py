"""Per-ray search for the boundary of the domain of attraction (docs/theory.md §7).

Each simulation is a :class:`~doa.loop.closedloop.ClosedLoop` run that ends as soon as its outcome is certain.
:func:`search_ray` bisects on ``[r_lo, r_hi]`` with the invariant *r_lo was certified to converge (or is 0)
and r_hi was seen not to converge (certified divergence, a bounded orbit, an undecided run) or is r_ncr*
until ``r_hi - r_lo <= tol r_hi``, then checks a few radii below ``r_lo``.

A run that ends its budget uncertified is continued and classified (:meth:`ClosedLoop.classify`,
:mod:`doa.loop.orbits`): a recurrent orbit is ``bounded`` at once; otherwise it is retried with
``RETRY_BUDGET`` times the budget and classified again, now also accepting a trendless (bounded) orbit.
``bounded`` and ``undecided`` runs are not in the domain as far as the search can tell: the bisection
continues below them, so ``r_lo`` is always the largest radius certified to converge.  The ray is ``ok``
when the upper end of the final bracket is a certified divergence, a bounded orbit or ``r_ncr``, and
``undecided`` when it is an unclassified run.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from doa.core.outcomes import (  # noqa: F401  (RAY_STATUSES re-exported)
    BOUNDED,
    CAPPED,
    CONVERGED,
    DIVERGED,
    INFEASIBLE,
    NO_EQUILIBRIUM,
    NOT_STAR,
    OK,
    OK_SIMULATED,
    RAY_STATUSES,
    SOLVER_FAILED,
    UNDECIDED,
)
from doa.loop.closedloop import ClosedLoop

STAR_CHECK = (0.25, 0.5, 0.75)  # fractions of r_lo re-simulated to catch non-star-shaped rays
RETRY_BUDGET = 4  # an undecided run is retried once with this many times the budget
MAX_HALVINGS = 60  # bisection steps from r_lo = 0 before the ray is given up as undecided
NOT_IN_DOMAIN = (DIVERGED, BOUNDED, UNDECIDED, INFEASIBLE)  # infeasible: outside a terminal MPC's X_N


@dataclass(frozen=True)
class RayResult:
    """Outcome of one ray search (like scipy's RootResults: bracket, status, counters).

    ``r_undecided`` / ``r_bounded``: the smallest radius whose run stayed undecided / was a bounded orbit.
    """

    r_lo: float
    r_hi: float
    r_ncr: float
    status: str
    n_sims: int
    n_steps: int
    n_bisect: int
    wall_s: float
    r_undecided: float = np.nan
    r_bounded: float = np.nan


class _Runs:
    """The simulations of one ray search: each radius run (retried and classified when undecided), counted."""

    def __init__(self, loop: ClosedLoop, d: np.ndarray):
        self.loop, self.d = loop, d
        self.n_sims = self.n_steps = 0
        self.seen = {UNDECIDED: np.nan, BOUNDED: np.nan}  # smallest radius of each outcome

    def __call__(self, r: float) -> str:
        loop, d = self.loop, self.d
        out, steps = loop.run(r * d)
        self.n_sims += 1
        self.n_steps += steps
        if out == UNDECIDED:  # a recurrent orbit is classified at once, anything else gets a longer run
            out, steps = loop.classify(band=False)
            self.n_steps += steps
        if out == UNDECIDED:
            out, steps = loop.run(r * d, RETRY_BUDGET * loop.max_steps)
            self.n_sims += 1
            self.n_steps += steps
            if out == UNDECIDED:
                out, steps = loop.classify(band=True)
                self.n_steps += steps
        if out in self.seen:
            self.seen[out] = r if math.isnan(self.seen[out]) else min(self.seen[out], r)
        return out


def _expand(sim: _Runs, r_start: float, r_cap: float) -> tuple[str, float, float, str]:
    """Double the radius from ``r_start`` until a run does not converge (no NCR bound along the ray).

    Returns ``(status, r_lo, r_hi, upper)``: ``capped`` once ``r_cap`` converges.
    """
    r, r_lo = r_start, 0.0
    while True:
        out = sim(r)
        if out == CONVERGED:
            r_lo = r
            if r >= r_cap:
                return CAPPED, r_lo, np.inf, "r_ncr"
            r *= 2
            continue
        if out in NOT_IN_DOMAIN:
            return OK, r_lo, r, out
        return SOLVER_FAILED, r_lo, np.inf, "r_ncr"


def _star_status(sim: _Runs, r_lo: float) -> str:
    """Re-simulate :data:`STAR_CHECK` fractions of ``r_lo``: ``ok``, or why the ray is not an interval."""
    for frac in STAR_CHECK:
        out = sim(frac * r_lo)
        if out != CONVERGED:
            if out in (DIVERGED, BOUNDED, INFEASIBLE):
                return NOT_STAR
            return UNDECIDED if out == UNDECIDED else SOLVER_FAILED
    return OK


def search_ray(loop: ClosedLoop, d: np.ndarray, tol: float = 1e-3, r_cap: float = 1e6,
               r_start: float = 1.0) -> RayResult:
    """Largest ``r`` with ``x0 = r d`` converging, bracketed to ``r_hi - r_lo <= tol r_hi``.

    Parameters
    ----------
    d : (n,) unit direction
    tol : relative bracket width
    r_cap : doubling cap when the NCR gives no bound along ``d`` (status ``capped`` when reached)
    r_start : first radius of the doubling
    """
    t0 = time.perf_counter()
    n_bisect = 0
    status = OK
    r_ncr = loop.ncr.radius(d)
    no_domain = getattr(loop, "status", None)  # no terminal set for this loop (doa.loop.belief): nothing certain
    if no_domain is not None:
        r_hi = 0.0 if no_domain == NO_EQUILIBRIUM else r_ncr  # no_equilibrium: the domain is empty
        return RayResult(0.0, r_hi, r_ncr, no_domain, 0, 0, 0, time.perf_counter() - t0)
    sim = _Runs(loop, d)
    r_lo, r_hi, upper = 0.0, r_ncr, "r_ncr"
    if not np.isfinite(r_ncr):  # no anti-stable mode excited: expand by doubling
        status, r_lo, r_hi, upper = _expand(sim, r_start, r_cap)
    # invariant: r_lo converged (or is 0), r_hi not seen to converge or is r_ncr, r_lo < r_hi
    while status == OK and r_hi - r_lo > tol * r_hi:
        if r_lo == 0 and n_bisect >= MAX_HALVINGS:
            break
        r = 0.5 * (r_lo + r_hi)
        out = sim(r)
        n_bisect += 1
        if out == CONVERGED:
            r_lo = r
        elif out in NOT_IN_DOMAIN:
            r_hi, upper = r, out
        else:
            status = SOLVER_FAILED
    if status == OK and (upper == UNDECIDED or r_lo == 0):
        status = UNDECIDED
    if status == OK and r_lo > 0:
        status = _star_status(sim, r_lo)
    if status == OK and not getattr(loop, "certified", True):
        status = OK_SIMULATED  # convergence seen in simulation only (a solver budget): not certified
    return RayResult(r_lo, r_hi, r_ncr, status, sim.n_sims, sim.n_steps, n_bisect, time.perf_counter() - t0,
                     sim.seen[UNDECIDED], sim.seen[BOUNDED])
