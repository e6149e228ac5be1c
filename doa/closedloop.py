"""A controller on its plant, with the certificates that end a run as soon as its outcome is certain.

:class:`ClosedLoop` simulates the unperturbed closed loop from ``x0`` (the estimator's unit of simulation):

* ``converged`` — certified by :class:`~doa.certificates.TerminalCertificate`;
* ``diverged`` — a modal coordinate left its null-controllable interval;
* ``undecided`` — the step budget ran out (never counted as converged);
* ``solver_failed:<status>`` — a QP solve failed.

:meth:`ClosedLoop.classify` continues an undecided run and names a recurrent or bounded orbit
``bounded`` (:mod:`doa.orbits`).
"""

from __future__ import annotations

import numpy as np

from .certificates import (
    NullControllableRegion,
    TerminalCertificate,
    check_prediction_growth,
    null_controllable_region,
)
from .controllers import estimable_controllers, is_estimable, make_controller
from .controllers.base import CondensedMPC
from .controllers.mpc import MPCController
from .controllers.protocols import OFFSET_TOL, near_origin_law
from .errors import ControllerError, DoaError, FaultError
from .fastloop import FusedLoop
from .orbits import ORBIT_WINDOW, classify_orbit
from .outcomes import CONVERGED, DIVERGED, SOLVED, UNDECIDED
from .plant import Plant


class ClosedLoop:
    """A controller on its plant with the certificates that end a run early.

    Parameters
    ----------
    plant, fault_name, controller : what to simulate
    params : controller parameters (horizon, weights, ...)
    max_steps : step budget of one run
    """

    x_end: np.ndarray | None = None  # last state of the last undecided run (continued by classify)

    def __init__(self, plant: Plant, fault_name: str, controller: str, params: dict | None = None,
                 max_steps: int = 2000):
        fault = plant.fault(fault_name)
        if plant.motors is not None:
            raise DoaError(f"plant {plant.name!r} has a position-dependent effectiveness B(x) (eq. 31): the estimator's "
                           "certificates assume a constant B; use a plant with a constant effectiveness")
        self.plant = plant
        check_prediction_growth(plant.A, (params or {}).get("N") or plant.defaults.N)
        self.ctl = make_controller(controller, plant, fault, **(params or {}))
        if not is_estimable(self.ctl):  # the controller declares its capabilities (controllers.Estimable)
            reason = getattr(self.ctl, "not_estimable_reason", "no fixed admissible set of virtual controls, "
                             "or no affine law near the origin")
            raise ControllerError(f"controller {controller!r} cannot be used by the estimator: {reason}; "
                                  f"estimable controllers: {', '.join(estimable_controllers())}")
        law = near_origin_law(self.ctl)  # x+ = A_cl x + a_cl near the origin, settling at law.x_eq
        if np.abs(law.x_eq).max() > OFFSET_TOL:
            # the loop settles at an offset: nothing reaches the origin (an offset below OFFSET_TOL, e.g. the
            # 1/gamma residual of the qp allocator, counts as convergence to x_eq, certified by law's region)
            raise FaultError(f"controller {controller!r} under fault {fault_name!r} does not have the origin as "
                             f"an equilibrium (its law near the origin settles at an offset of "
                             f"{np.abs(law.x_eq).max():.3g}; e.g. the naive u'Ru target with a stuck "
                             "actuator): its domain of attraction of the origin is empty")
        self.ncr: NullControllableRegion = null_controllable_region(plant.A, plant.Bv, self.ctl.v_range)
        self.cert = TerminalCertificate(law.A_cl, law.Gx, law.lo, law.hi)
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
            out = self.fused.run(x0, budget)
            self.x_end = self.fused.x_end if out[0] == UNDECIDED else None
            return out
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
        self.x_end = x
        if ncr.left(x):
            return DIVERGED, budget
        return UNDECIDED, budget

    def orbit(self, x0: np.ndarray, steps: int) -> tuple[str, np.ndarray]:
        """Up to ``steps`` states from ``x0`` (one ``controller.step`` each), stopping at a certificate.

        Returns ``(outcome, X)``: ``converged`` when a state is in the terminal ellipsoid (invariant, inside
        ``X_free``), ``diverged`` when one left the NCR, a solver status, else ``undecided``; ``X`` (T, n)
        the states before that.
        """
        A, ABv, ctl, cert, ncr = self.plant.A, self.ABv, self.ctl, self.cert, self.ncr
        x = np.array(x0, dtype=float)
        X = np.empty((steps, x.size))
        for t in range(steps):
            if ncr.left(x):
                return DIVERGED, X[:t]
            if cert.in_ellipsoid(x):
                return CONVERGED, X[:t]
            X[t] = x
            mv = ctl.step(x)
            if mv.status != SOLVED:
                return mv.status, X[: t + 1]
            x = A @ x + ABv @ np.minimum(np.maximum(mv.u, self.lo), self.hi)
        return UNDECIDED, X

    def classify(self, band: bool = True, steps: int = ORBIT_WINDOW) -> tuple[str, int]:
        """Continue the last undecided run for ``steps`` steps and classify it (:mod:`doa.orbits`).

        Returns ``(outcome, steps taken)``: ``converged``/``diverged`` if a certificate is met on the way,
        ``bounded`` for a recurrent (or, with ``band``, trendless) orbit, else ``undecided``.
        """
        out, X = self.orbit(self.x_end, steps)
        if out != UNDECIDED:
            return out, len(X)
        V = np.einsum("ij,jk,ik->i", X, self.cert.P, X) / self.cert.gamma
        return classify_orbit(X, V, band), steps


def _fusable(ctl) -> bool:
    """Whether ``ctl`` is an MPC whose step is exactly ``u = E z + e0`` of its condensed QP."""
    return (isinstance(ctl, MPCController) and type(ctl).step is MPCController.step
            and isinstance(getattr(ctl, "qp", None), CondensedMPC) and hasattr(ctl.qp, "cache"))


