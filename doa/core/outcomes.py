"""Outcome strings shared by the controllers, the simulators and the estimator (values, never exceptions).

* a controller step or a QP solve: :data:`SOLVED`, or ``"solver_failed:<piqp status>"``
  (:func:`solver_failed`);
* a controller step whose QP has no feasible point (a terminal-set MPC outside its feasible set):
  :data:`INFEASIBLE` (checked by a phase-one LP);
* one estimator run (:class:`doa.loop.closedloop.ClosedLoop`): :data:`CONVERGED`, :data:`DIVERGED`,
  :data:`UNDECIDED`, or a failed solve's status; a continued undecided run may be :data:`BOUNDED`
  (a recurrent or trendless orbit, :mod:`doa.loop.orbits`);
* one ray (:func:`doa.estimator.bisection.search_ray`): one of :data:`RAY_STATUSES`.
"""

from __future__ import annotations

SOLVED = "solved"
SOLVER_FAILED = "solver_failed"

CONVERGED, DIVERGED, UNDECIDED = "converged", "diverged", "undecided"
BOUNDED = "bounded"
INFEASIBLE = "infeasible"  # a QP with state-dependent bounds (a terminal set) has no solution here

# ray statuses
OK, CAPPED, NOT_STAR = "ok", "capped", "not_star_shaped"
# ... of a loop whose controller believes another fault or has a solver budget (docs/theory.md §11):
NO_EQUILIBRIUM = "no_equilibrium"  # the origin is not a fixed point of the loop: the domain is empty
NO_CERTIFICATE = "no_certificate"  # the origin is a fixed point, but no terminal set certifies the loop
OK_SIMULATED = "ok_simulated"  # a bracket whose convergence verdicts are simulated only (solver budget)
RAY_STATUSES = (OK, CAPPED, UNDECIDED, NOT_STAR, SOLVER_FAILED, NO_EQUILIBRIUM, NO_CERTIFICATE, OK_SIMULATED)


def solver_failed(detail: str) -> str:
    """Return the status of a failed solve, ``"solver_failed:<detail>"`` (the solver's status name)."""
    return f"{SOLVER_FAILED}:{detail}"


__all__ = ["SOLVED", "SOLVER_FAILED", "CONVERGED", "DIVERGED", "UNDECIDED", "BOUNDED", "INFEASIBLE", "OK",
           "CAPPED", "NOT_STAR", "NO_EQUILIBRIUM", "NO_CERTIFICATE", "OK_SIMULATED", "RAY_STATUSES",
           "solver_failed"]
