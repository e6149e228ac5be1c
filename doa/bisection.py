"""Per-ray search for the boundary of the domain of attraction (THEORY.md §5).

:class:`ClosedLoop` runs the unperturbed closed loop from ``x0`` until its outcome is certain:

* ``converged`` — certified by :class:`~doa.certificates.TerminalCertificate`;
* ``diverged`` — a modal coordinate left its null-controllable interval;
* ``undecided`` — the step budget ran out (never counted as converged);
* ``solver_failed:<status>`` — a QP solve failed.

:func:`search_ray` bisects on ``[r_lo, r_hi]`` with the invariant *r_lo was seen to converge and r_hi to
diverge (or is r_ncr)* until ``r_hi - r_lo <= tol r_hi``, then checks a few radii below ``r_lo``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .certificates import NullControllableRegion, TerminalCertificate, null_controllable_region
from .controllers import SOLVED, make_controller
from .controllers.base import CondensedMPC
from .controllers.mpc import MPCController
from .errors import DoaError, FaultError
from .fastloop import FusedLoop
from .plant import Plant

CONVERGED, DIVERGED, UNDECIDED = "converged", "diverged", "undecided"
# ray statuses
OK, CAPPED, NOT_STAR = "ok", "capped", "not_star_shaped"
RAY_STATUSES = (OK, CAPPED, UNDECIDED, NOT_STAR, "solver_failed")

ESTIMATOR_METHODS = ("v_range", "free_region")  # what a controller class must offer to be estimated
ESTIMATOR_NEEDS = (*ESTIMATOR_METHODS, "A_cl")  # ... and its instances (A_cl: the unconstrained closed loop)
EQUILIBRIUM_TOL = 1e-10  # largest |x+| at x = 0 of the unconstrained law for the origin to count as equilibrium
STAR_CHECK = (0.25, 0.5, 0.75)  # fractions of r_lo re-simulated to catch non-star-shaped rays
RETRY_BUDGET = 4  # an undecided run is retried once with this many times the budget


@dataclass(frozen=True)
class RayResult:
    """Outcome of one ray search (like scipy's RootResults: bracket, status, counters)."""

    r_lo: float
    r_hi: float
    r_ncr: float
    status: str
    n_sims: int
    n_steps: int
    n_bisect: int
    wall_s: float
    r_undecided: float = np.nan


def estimable_controllers() -> list[str]:
    """Registered controllers the estimator can use (they offer :data:`ESTIMATOR_NEEDS`)."""
    from .controllers.base import _REGISTRY

    return sorted(n for n, cls in _REGISTRY.items() if all(hasattr(cls, a) for a in ESTIMATOR_METHODS))


class ClosedLoop:
    """A controller on its plant with the certificates that end a run early.

    Parameters
    ----------
    plant, fault_name, controller : what to simulate
    params : controller parameters (horizon, weights, ...)
    max_steps : step budget of one run
    """

    def __init__(self, plant: Plant, fault_name: str, controller: str, params: dict | None = None,
                 max_steps: int = 2000):
        fault = plant.fault(fault_name)
        if plant.motors is not None:
            raise DoaError(f"plant {plant.name!r} has a position-dependent effectiveness B(x) (eq. 31): the estimator's "
                           "certificates assume a constant B; use a plant with a constant effectiveness")
        self.plant = plant
        self.ctl = make_controller(controller, plant, fault, **(params or {}))
        missing = [a for a in ESTIMATOR_NEEDS if not hasattr(self.ctl, a)]
        if missing:
            raise DoaError(f"controller {controller!r} cannot be used by the estimator: it has no "
                           f"{', '.join(missing)} (no fixed admissible set of virtual controls, or no linear law "
                           f"near the origin); estimable controllers: {', '.join(estimable_controllers())}")
        a_cl = getattr(self.ctl, "a_cl", None)
        if a_cl is not None and np.abs(a_cl).max() > EQUILIBRIUM_TOL:
            # x+ = A_cl x + a_cl near the origin: the loop settles at an offset, nothing reaches the origin,
            # and a terminal set for x+ = A_cl x would certify convergence falsely
            raise FaultError(f"controller {controller!r} under fault {fault_name!r} does not have the origin as "
                             f"an equilibrium (its unconstrained move at x = 0 pushes the state by "
                             f"{np.abs(a_cl).max():.3g}; e.g. the naive u'Ru target with a stuck actuator): "
                             "its domain of attraction of the origin is empty")
        self.ncr: NullControllableRegion = null_controllable_region(plant.A, plant.Bv, self.ctl.v_range)
        self.cert = TerminalCertificate(self.ctl.A_cl, *self.ctl.free_region())
        self.max_steps = max_steps
        self.lo, self.hi = fault.pinned()
        self.ABv = plant.Bv @ fault.B_eff(plant.B)
        self.fused = None
        if _fusable(self.ctl):  # the MPC step as one mat-vec per active set (doa.fastloop)
            self.fused = FusedLoop(plant.A, self.ABv, self.lo, self.hi, self.ctl, self.ncr, self.cert)

    def run(self, x0: np.ndarray, budget: int | None = None) -> tuple[str, int]:
        """Simulate from ``x0`` until certain; return ``(outcome, QP steps taken)``."""
        budget = self.max_steps if budget is None else budget
        if self.fused is not None:
            return self.fused.run(x0, budget)
        return self.run_steps(x0, budget)

    def run_steps(self, x0: np.ndarray, budget: int | None = None) -> tuple[str, int]:
        """:meth:`run` one ``controller.step`` at a time (any controller; the reference for the fused loop)."""
        A, ABv, ctl, cert, ncr = self.plant.A, self.ABv, self.ctl, self.cert, self.ncr
        lo, hi = self.lo, self.hi
        x = np.array(x0, dtype=float)
        budget = self.max_steps if budget is None else budget
        next_try = 0  # roll-out attempts back off after a failure
        wait = 1
        for t in range(budget):
            if ncr.left(x):
                return DIVERGED, t
            if t >= next_try and cert.in_free(x):
                ok, _ = cert.certifies(x)
                if ok:
                    return CONVERGED, t
                next_try, wait = t + wait, wait * 2
            mv = ctl.step(x)
            if mv.status != SOLVED:
                return mv.status, t + 1
            u = np.minimum(np.maximum(mv.u, lo), hi)
            x = A @ x + ABv @ u
        if ncr.left(x):
            return DIVERGED, budget
        return UNDECIDED, budget


def _fusable(ctl) -> bool:
    """Whether ``ctl`` is an MPC whose step is exactly ``u = E z + e0`` of its condensed QP."""
    return (isinstance(ctl, MPCController) and type(ctl).step is MPCController.step
            and isinstance(getattr(ctl, "qp", None), CondensedMPC) and hasattr(ctl.qp, "cache"))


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
    n_sims = n_steps = n_bisect = 0
    status = OK
    r_ncr = loop.ncr.radius(d)

    def sim(r):
        nonlocal n_sims, n_steps
        out, steps = loop.run(r * d)
        n_sims += 1
        n_steps += steps
        if out == UNDECIDED:
            out, steps = loop.run(r * d, RETRY_BUDGET * loop.max_steps)
            n_sims += 1
            n_steps += steps
        return out

    r_lo, r_hi = 0.0, r_ncr
    r_und = np.nan
    if not np.isfinite(r_ncr):  # no anti-stable mode excited: expand by doubling
        r = r_start
        while True:
            out = sim(r)
            if out == CONVERGED:
                r_lo = r
                if r >= r_cap:
                    status, r_hi = CAPPED, np.inf
                    break
                r *= 2
                continue
            if out == DIVERGED:
                r_hi = r
            elif out == UNDECIDED:
                status, r_hi, r_und = UNDECIDED, np.inf, r
            else:
                status, r_hi = "solver_failed", np.inf
            break
    # invariant: r_lo converged (or is 0), r_hi diverged or is r_ncr, r_lo < r_hi
    while status == OK and r_hi - r_lo > tol * r_hi:
        r = 0.5 * (r_lo + r_hi)
        out = sim(r)
        n_bisect += 1
        if out == CONVERGED:
            r_lo = r
        elif out == DIVERGED:
            r_hi = r
        elif out == UNDECIDED:
            status, r_und = UNDECIDED, r
        else:
            status = "solver_failed"
    if status == OK and r_lo > 0:
        for frac in STAR_CHECK:
            out = sim(frac * r_lo)
            if out != CONVERGED:
                status = NOT_STAR if out == DIVERGED else (UNDECIDED if out == UNDECIDED else "solver_failed")
                r_und = frac * r_lo if out == UNDECIDED else r_und
                break
    return RayResult(r_lo, r_hi, r_ncr, status, n_sims, n_steps, n_bisect, time.perf_counter() - t0, r_und)
