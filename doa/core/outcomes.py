"""Outcome strings shared by the controllers, the simulators and the estimator (values, never exceptions).

* a controller step or a QP solve: :data:`SOLVED`, or ``"solver_failed:<piqp status>"``
  (:func:`solver_failed`);
* a controller step whose QP has no feasible point (a terminal-set MPC outside its feasible set):
  :data:`INFEASIBLE` (checked by a phase-one LP);
* one estimator run (:class:`doa.loop.closedloop.ClosedLoop`): :data:`CONVERGED`, :data:`DIVERGED`,
  :data:`UNDECIDED`, or a failed solve's status; a continued undecided run may be :data:`BOUNDED`
  (a recurrent orbit, :mod:`doa.loop.orbits`) or :data:`BOUNDED_BAND` (a trendless one); both are heuristic
  verdicts (tolerance tests on a finite window), never certificates;
* one ray (:func:`doa.estimator.bisection.search_ray`): one of :data:`RAY_STATUSES`.
"""

from __future__ import annotations

SOLVED = "solved"
SOLVER_FAILED = "solver_failed"

CONVERGED, DIVERGED, UNDECIDED = "converged", "diverged", "undecided"
BOUNDED = "bounded"  # the recurrence test: the orbit revisits a state to a relative tolerance
BOUNDED_BAND = "bounded_band"  # the band test: the orbit's Lyapunov level shows no trend over a window
INFEASIBLE = "infeasible"  # a QP with state-dependent bounds (a terminal set) has no solution here

# ray statuses
OK, CAPPED, NOT_STAR = "ok", "capped", "not_star_shaped"
# ... of a loop whose controller believes another fault or has a solver budget (docs/theory.md §11):
NO_EQUILIBRIUM = "no_equilibrium"  # the origin is not a fixed point of the loop: the domain is empty
NO_CERTIFICATE = "no_certificate"  # the origin is a fixed point, but no terminal set certifies the loop
OK_SIMULATED = "ok_simulated"  # a bracket whose convergence verdicts are simulated only (solver budget)
ORBIT_HEURISTIC = "orbit_heuristic"  # r_hi only judged non-converging by an orbit test (r_lo: decided_by)
RAY_STATUSES = (OK, CAPPED, UNDECIDED, NOT_STAR, SOLVER_FAILED, NO_EQUILIBRIUM, NO_CERTIFICATE, OK_SIMULATED,
                ORBIT_HEURISTIC)

# what decided each end of a ray's bracket (the ``decided_by`` column, ``"<lower>/<upper>"``)
BY_TERMINAL = "terminal_set"  # r_lo: a run certified to converge (terminal-set roll-out)
BY_SIMULATED = "simulated"  # r_lo: a run seen to converge in simulation only (no certificate)
BY_NONE = "none"  # r_lo = 0: no run converged (or the loop has no domain)
BY_NCR_BOUND = "ncr_bound"  # r_hi = r_ncr: the null-controllable region's bound (certified)
BY_NCR_EXIT = "ncr_exit"  # r_hi: a run left the null-controllable region (certified divergence)
BY_INFEASIBLE = "infeasible"  # r_hi: a terminal-set MPC's QP has no feasible point there (phase-one LP)
BY_CYCLE = "cycle_test"  # r_hi: a run the recurrence test judged a cycle (heuristic)
BY_BAND = "band_test"  # r_hi: a run the band test judged bounded (heuristic)
BY_BUDGET = "budget"  # r_hi: a run that ended its step budget unclassified
BY_CAP = "cap"  # r_hi = inf: no divergence up to r_cap
BY_SOLVER = "solver"  # r_hi: a failed solve ended the search
BY_NO_EQUILIBRIUM = "no_equilibrium"  # r_hi = 0: the origin is not a fixed point of the loop (certain)
LOWER_BY = (BY_TERMINAL, BY_SIMULATED, BY_NONE)
UPPER_BY = (BY_NCR_BOUND, BY_NCR_EXIT, BY_INFEASIBLE, BY_CYCLE, BY_BAND, BY_BUDGET, BY_CAP, BY_SOLVER,
            BY_NO_EQUILIBRIUM)
# an ``ok`` row is terminal_set / one of these; an infeasible QP is outside a terminal MPC's domain for
# certain
CERTIFIED_UPPER = (BY_NCR_BOUND, BY_NCR_EXIT, BY_INFEASIBLE)


def decided_by(lower: str, upper: str) -> str:
    """Return a bracket's ``decided_by`` value ``"<lower>/<upper>"`` (:data:`LOWER_BY`, :data:`UPPER_BY`)."""
    return f"{lower}/{upper}"


def decided_sides(value: str) -> tuple[str, str]:
    """``(lower, upper)`` of a ``decided_by`` value (``("", "")`` for rows written before the column)."""
    lower, _, upper = str(value or "").partition("/")
    return lower, upper


def solver_failed(detail: str) -> str:
    """Return the status of a failed solve, ``"solver_failed:<detail>"`` (the solver's status name)."""
    return f"{SOLVER_FAILED}:{detail}"


__all__ = ["SOLVED", "SOLVER_FAILED", "CONVERGED", "DIVERGED", "UNDECIDED", "BOUNDED", "BOUNDED_BAND",
           "INFEASIBLE", "OK", "CAPPED", "NOT_STAR", "NO_EQUILIBRIUM", "NO_CERTIFICATE", "OK_SIMULATED",
           "ORBIT_HEURISTIC", "RAY_STATUSES", "BY_TERMINAL", "BY_SIMULATED", "BY_NONE", "BY_NCR_BOUND",
           "BY_NCR_EXIT", "BY_INFEASIBLE", "BY_CYCLE", "BY_BAND", "BY_BUDGET", "BY_CAP", "BY_SOLVER",
           "BY_NO_EQUILIBRIUM", "LOWER_BY", "UPPER_BY", "CERTIFIED_UPPER",
           "decided_by", "decided_sides", "solver_failed"]
