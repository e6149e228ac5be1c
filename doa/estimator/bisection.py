"""Per-ray search for the boundary of the domain of attraction (docs/theory.md §7).

Each simulation is a :class:`~doa.loop.closedloop.ClosedLoop` run that ends as soon as its outcome is certain.
:func:`search_ray` bisects on ``[r_lo, r_hi]`` with the invariant *r_lo was certified to converge (or is 0)
and r_hi was seen not to converge (certified divergence, a bounded orbit, an undecided run) or is r_ncr*
until ``r_hi - r_lo <= tol r_hi``, then checks a few radii below ``r_lo``.

A run that ends its budget uncertified is continued and classified (:meth:`ClosedLoop.classify`,
:mod:`doa.loop.orbits`): a recurrent orbit is ``bounded`` at once; otherwise it is retried with
``RETRY_BUDGET`` times the budget and classified again, now also accepting a trendless orbit
(``bounded_band``).
``bounded`` and ``undecided`` runs are not in the domain as far as the search can tell: the bisection
continues below them, so ``r_lo`` is always the largest radius certified to converge.

Every ray records what decided each end of its bracket (``decided_by``, ``"<lower>/<upper>"``,
:func:`doa.core.outcomes.decided_by`): the lower end ``terminal_set`` (a certified convergence),
``simulated`` (convergence seen in simulation only) or ``none`` (``r_lo = 0``); the upper end ``ncr_bound``
(``r_hi = r_ncr``), ``ncr_exit`` (a run left the NCR), ``cycle_test`` / ``band_test`` (the orbit
heuristics), ``budget`` (an unclassified run), ``cap`` or ``solver``.  The ray is ``ok`` only when both ends
are certified (``terminal_set`` / ``ncr_bound`` or ``ncr_exit``), ``orbit_heuristic`` when the upper end is
an orbit test, ``undecided`` when it is an unclassified run (or nothing converged), ``ok_simulated`` when the
lower end is a simulation.

**Fewer runs, the same bracket.**  The bisection's radii are fixed by its outcomes, so a run is needed only
where the outcomes so far do not settle it.  If the converging radii along the ray form an interval ``[0,
r*)``, a radius at or below one that converged converges and one at or above one that did not, does not
(:class:`_Known`).  So the radius an all-converging bisection ends on, ``r_ncr (1 - 2^-k)``
(:func:`path_end`), is run first: when it converges, it is the bisection's final ``r_lo`` and no other
bisection radius needs a run (most rays of a stuck actuator end there).  A guess of the boundary (the same ray
at the previous sweep point) runs the two ends of the bracket it would give and, when one misses, radii of the
bisection at widening distances on that side (:data:`GUESS_WIDTHS`).  Then
:func:`doa.estimator.steering.steer` runs radii of the bisection picked by a model of the runs' step counts
near the boundary, and the bisection runs only the radii still not implied.  The final ``r_lo`` and ``r_hi``
are always simulated.  If either contradicts what was implied, or the star check fails, the ray is not an
interval and the plain bisection is run (every radius simulated, the runs so far reused), so such a ray gets
the plain bisection's result too.  The result differs from the plain bisection's only where a radius it would
simulate, and this search does not, contradicts the runs made here (a hole, or a solver failure, the search
never visits); then the bracket is still certified (``r_lo`` converged, ``r_hi`` did not or is ``r_ncr``).
``n_bisect`` counts the radii run to bracket the boundary (probe, guess and steered runs included, the
doubling and the star check not).

The star check is run on every ray that would be ``ok``: its radii are below ``r_lo``, and a radius below
one that converged is implied to converge only if the converging radii form an interval, which is what the
check tests (docs/performance.md §0).  A star radius already run in the search is recalled, not rerun.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from doa.core.outcomes import (  # noqa: F401  (RAY_STATUSES re-exported)
    BOUNDED,
    BOUNDED_BAND,
    BY_BAND,
    BY_BUDGET,
    BY_CAP,
    BY_CYCLE,
    BY_INFEASIBLE,
    BY_NCR_BOUND,
    BY_NCR_EXIT,
    BY_NO_EQUILIBRIUM,
    BY_NONE,
    BY_SIMULATED,
    BY_SOLVER,
    BY_TERMINAL,
    CAPPED,
    CONVERGED,
    DIVERGED,
    INFEASIBLE,
    NO_EQUILIBRIUM,
    NOT_STAR,
    OK,
    OK_SIMULATED,
    ORBIT_HEURISTIC,
    RAY_STATUSES,
    SOLVER_FAILED,
    UNDECIDED,
)
from doa.estimator.steering import MAX_HALVINGS, path_end, path_length, steer, steps_per_e_fold  # noqa: F401
from doa.loop.closedloop import ClosedLoop

STAR_CHECK = (0.25, 0.5, 0.75)  # fractions of r_lo re-simulated to catch non-star-shaped rays
RETRY_BUDGET = 4  # an undecided run is retried once with this many times the budget
# infeasible: outside a terminal MPC's feasible set X_N
NOT_IN_DOMAIN = (DIVERGED, BOUNDED, BOUNDED_BAND, UNDECIDED, INFEASIBLE)
IMPLIED_OUT = "implied_out"  # not in the domain, implied by a smaller radius that was not (never stored)
FROM_NCR = "r_ncr"  # the bracket's upper end is still r_ncr (search-internal, mapped to BY_NCR_BOUND)
FROM_SOLVER = "solver"  # a failed solve ended the search (search-internal, mapped to BY_SOLVER)
# what decided r_hi, from the outcome that set it
UPPER_OF = {FROM_NCR: BY_NCR_BOUND, DIVERGED: BY_NCR_EXIT, INFEASIBLE: BY_INFEASIBLE, BOUNDED: BY_CYCLE,
            BOUNDED_BAND: BY_BAND, UNDECIDED: BY_BUDGET, FROM_SOLVER: BY_SOLVER}
HEURISTIC_UPPER = (BY_CYCLE, BY_BAND)


@dataclass(frozen=True)
class RayResult:
    """Outcome of one ray search (like scipy's RootResults: bracket, status, counters).

    ``r_undecided`` / ``r_bounded``: the smallest radius whose run stayed undecided / was a bounded orbit.
    ``lower_by`` / ``upper_by``: what decided ``r_lo`` / ``r_hi`` (:data:`doa.core.outcomes.LOWER_BY`,
    :data:`~doa.core.outcomes.UPPER_BY`); ``decided_by`` joins them as the results column stores it.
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
    lower_by: str = BY_NONE
    upper_by: str = BY_NCR_BOUND

    @property
    def decided_by(self) -> str:
        """``"<lower_by>/<upper_by>"``, the results column."""
        return f"{self.lower_by}/{self.upper_by}"


class _Runs:
    """The simulations of one ray search: each radius run once (retried and classified if undecided).

    Outcomes are kept per radius, so a radius asked twice is simulated once.  ``seen`` (the smallest radius of
    each of ``undecided`` / ``bounded``) counts only the radii the search *uses* (:meth:`__call__`), not those
    run ahead of it (:meth:`probe`), so it is the same as a plain bisection's.
    """

    def __init__(self, loop: ClosedLoop, d: np.ndarray):
        self.loop, self.d = loop, d
        self.n_sims = self.n_steps = self.n_radii = 0
        self.outcomes: dict[float, str] = {}
        self.first: dict[float, tuple[str, int]] = {}  # certain first runs: radius -> (outcome, steps)
        self.checked: set[float] = set()  # radii first simulated by a star check
        self.seen = {UNDECIDED: np.nan, BOUNDED: np.nan}  # smallest radius of each outcome

    def __call__(self, r: float) -> str:
        out = self.probe(r)
        seen = BOUNDED if out == BOUNDED_BAND else out  # r_bounded: either orbit test
        if seen in self.seen:
            self.seen[seen] = r if math.isnan(self.seen[seen]) else min(self.seen[seen], r)
        return out

    def probe(self, r: float) -> str:
        """Return the outcome at ``r`` (simulated on the first ask), not recorded in ``seen``."""
        out = self.outcomes.get(r)
        if out is None:
            out = self.outcomes[r] = self._simulate(r)
        return out

    def _simulate(self, r: float) -> str:
        loop, d = self.loop, self.d
        out, steps = loop.run(r * d)
        self.n_sims += 1
        self.n_radii += 1
        self.n_steps += steps
        if out in (CONVERGED, DIVERGED):
            self.first[r] = (out, steps)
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
                return CAPPED, r_lo, np.inf, FROM_NCR
            r *= 2
            continue
        if out in NOT_IN_DOMAIN:
            return OK, r_lo, r, out
        return SOLVER_FAILED, r_lo, np.inf, FROM_SOLVER


def _final_status(sim: _Runs, status: str, r_lo: float, upper: str) -> tuple[str, bool]:
    """Return the ray's status from its final bracket (star-checked if ``ok``), false if the check failed."""
    if status == OK and (upper == UNDECIDED or r_lo == 0):
        return UNDECIDED, True
    if status == OK:
        status = _star_status(sim, r_lo)
        return status, status == OK
    return status, True


def _star_status(sim: _Runs, r_lo: float) -> str:
    """Re-simulate :data:`STAR_CHECK` fractions of ``r_lo``: ``ok``, or why the ray is not an interval."""
    for frac in STAR_CHECK:
        if frac * r_lo not in sim.outcomes:
            sim.checked.add(frac * r_lo)
        out = sim(frac * r_lo)
        if out != CONVERGED:
            if out in (DIVERGED, BOUNDED, BOUNDED_BAND, INFEASIBLE):
                return NOT_STAR
            return UNDECIDED if out == UNDECIDED else SOLVER_FAILED
    return OK


class _Known:
    """What the runs so far imply if the converging radii along the ray form an interval ``[0, r*)``.

    ``lo`` is the largest radius run that converged, ``hi`` the smallest run that did not (diverged, bounded
    or undecided); a radius ``<= lo`` is then implied to converge and one ``>= hi`` implied not to.
    """

    def __init__(self):
        self.lo, self.hi = 0.0, math.inf

    def add(self, r: float, out: str) -> None:
        if out == CONVERGED:
            self.lo = max(self.lo, r)
        elif out in NOT_IN_DOMAIN:
            self.hi = min(self.hi, r)

    def run(self, sim: _Runs, r: float) -> str:
        """Run ``r`` ahead of the bisection (:meth:`_Runs.probe`, not in ``seen``) and add its outcome."""
        out = sim.probe(r)
        self.add(r, out)
        return out

    def outcome(self, sim: _Runs, r: float) -> str:
        """Return the outcome at ``r``: run (or recalled) unless implied by the runs so far."""
        if r not in sim.outcomes:
            if r <= self.lo:
                return CONVERGED
            if r >= self.hi:
                return IMPLIED_OUT
        out = sim(r)
        self.add(r, out)
        return out


def _bisect(sim: _Runs, r_lo: float, r_hi: float, upper: str, tol: float,
            known: _Known | None) -> tuple[str, float, float, str, bool]:
    """Bisect ``[r_lo, r_hi]``; with ``known`` the radii it implies are not simulated.

    Returns ``(status, r_lo, r_hi, upper, consistent)``.  The final ends are always simulated: ``consistent``
    is false when one of them contradicts what was implied (the ray is then not an interval).
    """
    status, n = OK, 0
    outcome = sim if known is None else (lambda r: known.outcome(sim, r))
    # invariant: r_lo converged (or is 0), r_hi not seen to converge or is r_ncr, r_lo < r_hi
    while r_hi - r_lo > tol * r_hi:
        if r_lo == 0 and n >= MAX_HALVINGS:
            break
        r = 0.5 * (r_lo + r_hi)
        out = outcome(r)
        n += 1
        if out == CONVERGED:
            r_lo = r
        elif out in NOT_IN_DOMAIN or out == IMPLIED_OUT:
            r_hi, upper = r, out
        else:
            status, upper = SOLVER_FAILED, FROM_SOLVER
            break
    if known is None:
        return status, r_lo, r_hi, upper, True
    if upper == IMPLIED_OUT:
        upper = sim(r_hi)
        if upper not in NOT_IN_DOMAIN:
            return status, r_lo, r_hi, upper, False
    if r_lo > 0 and sim(r_lo) != CONVERGED:
        return status, r_lo, r_hi, upper, False
    return status, r_lo, r_hi, upper, True


GUESS_WIDTHS = (0.01, 0.04, 0.16, 0.64)  # relative distances from a guess tried when its own bracket misses


def _probe(sim: _Runs, known: _Known, r_ncr: float, tol: float, r_guess: float | None) -> None:
    """Run the ends of the bracket a bisection ends on if the boundary is at ``r_guess`` (or at r_ncr).

    The bisection of ``[0, r_ncr]`` that never sees a divergence ends on ``[r_ncr (1 - 2^-k), r_ncr]``: one
    run there settles most rays.  A guess below that (the previous sweep point's radius) runs the two ends of
    its final bracket; when both fit, no radius of the bisection needs a simulation.  When one misses, the
    boundary is looked for on that side at :data:`GUESS_WIDTHS` relative distances from the guess (each the
    lower end of the final bracket there, a radius of the bisection), so a guess off by 1 % leaves a window
    of about ``0.01 / tol`` final brackets for the bisection instead of the whole ray.
    """
    top, _ = path_end(0.0, r_ncr, tol, r_ncr)

    def run(r: float) -> bool:
        out = sim.probe(r) if r > 0 else CONVERGED
        known.add(r, out)
        return out == CONVERGED

    if r_guess is not None and math.isfinite(r_guess) and 0 < r_guess < top:
        a, c = path_end(0.0, r_ncr, tol, r_guess)
        if not run(a):  # the boundary is below the guess's bracket
            for w in GUESS_WIDTHS:
                q = path_end(0.0, r_ncr, tol, r_guess * (1 - w))[0]
                if q <= known.lo or run(q):
                    return
            return
        if not run(c):
            return
        for w in GUESS_WIDTHS:  # the boundary is above the guess's bracket
            q = path_end(0.0, r_ncr, tol, r_guess * (1 + w))[0]
            if q >= top:
                break
            if q > known.lo and not run(q):
                return
    if top > 0 and top > known.lo:
        known.add(top, sim.probe(top))


def _steps_per_e_fold(loop) -> float | None:
    """Return the model's slope for ``loop``'s plant (:func:`doa.estimator.steering.steps_per_e_fold`)."""
    plant = getattr(loop, "plant", None)
    return None if plant is None else steps_per_e_fold(plant.A)


def search_ray(loop: ClosedLoop, d: np.ndarray, tol: float = 1e-3, r_cap: float = 1e6,
               r_start: float = 1.0, r_guess: float | None = None) -> RayResult:
    """Largest ``r`` with ``x0 = r d`` converging, bracketed to ``r_hi - r_lo <= tol r_hi``.

    The result is the bracket a plain bisection of ``[0, r_ncr]`` ends on (module docstring), found with
    fewer runs: the radius where a bisection that never sees a divergence ends is run first (and, with
    ``r_guess``, the ends of the bracket the guess would give); then the bisection runs only the radii those
    runs do not imply, assuming the converging radii form an interval.  The final ``r_lo`` and ``r_hi`` are
    always simulated; if either contradicts the assumption, the plain bisection is run (reusing the runs).

    Parameters
    ----------
    d : (n,) unit direction
    tol : relative bracket width
    r_cap : doubling cap when the NCR gives no bound along ``d`` (status ``capped`` when reached)
    r_start : first radius of the doubling
    r_guess : a radius near the boundary, optional (the same ray at a neighbouring sweep point); it changes
        only the number of runs, not the bracket
    """
    t0 = time.perf_counter()
    status = OK
    r_ncr = loop.ncr.radius(d)
    # no terminal set for this loop (doa.loop.belief): nothing certain
    no_domain = getattr(loop, "status", None)
    if no_domain is not None:
        empty = no_domain == NO_EQUILIBRIUM  # no_equilibrium: the domain is empty
        return RayResult(0.0, 0.0 if empty else r_ncr, r_ncr, no_domain, 0, 0, 0, time.perf_counter() - t0,
                         lower_by=BY_NONE, upper_by=BY_NO_EQUILIBRIUM if empty else BY_NCR_BOUND)
    sim = _Runs(loop, d)
    r_lo, r_hi, upper = 0.0, r_ncr, FROM_NCR
    known = _Known()
    if not np.isfinite(r_ncr):  # no anti-stable mode excited: expand by doubling
        status, r_lo, r_hi, upper = _expand(sim, r_start, r_cap)
    n0 = sim.n_radii  # the doubling's runs are not bisection runs
    if np.isfinite(r_ncr):
        _probe(sim, known, r_ncr, tol, r_guess)
        b = _steps_per_e_fold(loop)
        if status == OK and b is not None and known.hi < r_ncr:
            steer(lambda r: known.run(sim, r), known, sim.first, r_ncr, tol, b, CONVERGED, DIVERGED)
    if status == OK:
        start = (r_lo, r_hi, upper)
        status, r_lo, r_hi, upper, consistent = _bisect(sim, *start, tol, known)
        status, star_ok = _final_status(sim, status, r_lo, upper) if consistent else (status, False)
        if not star_ok:  # not an interval: the plain bisection and its star check, every radius simulated
            sim.seen = {UNDECIDED: np.nan, BOUNDED: np.nan}
            status, r_lo, r_hi, upper, _ = _bisect(sim, *start, tol, None)
            status, _ = _final_status(sim, status, r_lo, upper)
    n_bisect = sim.n_radii - n0 - len(sim.checked)
    certified = getattr(loop, "certified", True)
    lower = BY_NONE if r_lo == 0 else (BY_TERMINAL if certified else BY_SIMULATED)
    upper_by = BY_CAP if status == CAPPED else UPPER_OF[upper]
    # an orbit-test upper end wins: its r_hi is no upper bound, whatever decided r_lo (decided_by says which)
    if status == OK and upper_by in HEURISTIC_UPPER:
        status = ORBIT_HEURISTIC  # r_hi judged by a tolerance test on a finite window, not certified
    elif status == OK and not certified:
        status = OK_SIMULATED  # convergence seen in simulation only (a solver budget): not certified
    return RayResult(r_lo, r_hi, r_ncr, status, sim.n_sims, sim.n_steps, n_bisect, time.perf_counter() - t0,
                     sim.seen[UNDECIDED], sim.seen[BOUNDED], lower, upper_by)
