"""A controller on its plant, with the certificates that end a run as soon as its outcome is certain.

:class:`ClosedLoop` simulates the unperturbed closed loop from ``x0`` (the estimator's unit of simulation):

* ``converged`` — certified by :class:`~doa.loop.certificates.TerminalCertificate`;
* ``diverged`` — a modal coordinate left its null-controllable interval;
* ``undecided`` — the step budget ran out (never counted as converged);
* ``solver_failed:<status>`` — a QP solve failed.

:meth:`ClosedLoop.classify` continues an undecided run and names a recurrent or bounded orbit
``bounded`` (:mod:`doa.loop.orbits`).
"""

from __future__ import annotations

import numpy as np

from doa.controllers import estimable_controllers, is_estimable, make_controller
from doa.controllers.base import CondensedMPC
from doa.controllers.mpc import MPCController
from doa.controllers.protocols import OFFSET_TOL, near_origin_law, relative_offset
from doa.core.errors import ControllerError, DoaError, FaultError
from doa.core.outcomes import CONVERGED, DIVERGED, SOLVED, UNDECIDED
from doa.loop.belief import LoopCertificate
from doa.loop.certificates import (
    NullControllableRegion,
    TerminalCertificate,
    check_prediction_growth,
    null_controllable_region,
)
from doa.loop.fastloop import FusedLoop
from doa.loop.orbits import ORBIT_WINDOW, classify_orbit
from doa.plant.actuators import check_detection_delay, nominal_condition
from doa.plant.model import Plant
from doa.plant.step import PlantStep

SIM_CONVERGED = 1e-4  # a budgeted run counts as converged inside this fraction of the terminal ellipsoid
SIM_ZERO = 1e-8  # a dynamic scheme's run counts as converged once |x|_inf <= SIM_ZERO |x0|_inf (simulation)


class ClosedLoop:
    """A controller on its plant with the certificates that end a run early.

    Parameters
    ----------
    plant, fault_name, controller : what to simulate; ``fault_name`` is the plant's TRUE condition
    params : controller parameters (horizon, weights, ``max_iter`` solver budget, ...)
    max_steps : step budget of one run
    believed : the fault the controller is designed for (default: ``fault_name``, instant exact knowledge)
    detection_delay : for the first ``K`` samples of every run the controller acting is the ``none`` design
        (the plant's fault ``none``, else its nominal limits), then the believed fault's design
    rates : apply the true condition's rate limits (eq. 9); the actuators start at rest, ``u(-1)``
    model : the plant the controllers are designed on (default: ``plant``); ``plant`` is then the TRUE plant
        the loop runs on (same dimensions; its fault ``fault_name`` is the true condition), and the
        certificates are those of a controller that does not know its plant (docs/theory.md §14)

    With ``believed`` the plant's fault, ``detection_delay = 0`` and ``rates = False`` this is the loop of
    instant, exact knowledge, built from the same objects as always (docs/theory.md §11).  Otherwise the
    divergence certificate and ``r_ncr`` come from the true attainable set, and convergence from the terminal
    set of the believed controller on the true plant (:class:`doa.loop.belief.LoopCertificate`); ``status`` is
    ``no_equilibrium`` or ``no_certificate`` when there is none (``cert`` is then None and no run converges).
    A controller with a solver budget (``max_iter``) is certified by simulation only (``certified`` False).
    """

    x_end: np.ndarray | None = None  # last state of the last undecided run (continued by classify)
    u_end: np.ndarray | None = None  # ... and its last actuator position (rate limits only)

    def __init__(self, plant: Plant, fault_name: str, controller: str, params: dict | None = None,
                 max_steps: int = 2000, believed: str | None = None, detection_delay: int = 0,
                 rates: bool = False, model: Plant | None = None):
        fault = plant.fault(fault_name)
        believed = fault_name if believed is None else believed
        design = plant if model is None or model is plant else model  # the plant the controller is built on
        bel = design.fault(believed)
        check_detection_delay(detection_delay)
        if plant.motors is not None:
            raise DoaError(f"plant {plant.name!r} has a position-dependent effectiveness B(x) (eq. 31): the "
                           "estimator's certificates assume a constant B; use a plant with a constant "
                           "effectiveness")
        if rates and fault.rate is None:
            raise DoaError(f"rates: fault {fault_name!r} of plant {plant.name!r} has no rate limits "
                           "(add 'rate' or 'rate_deg' to its [limits] or fault table)")
        self.plant, self.fault, self.believed = plant, fault, bel
        self.design = design
        # the controller is designed for the plant's own condition (and on the plant itself)
        self.knows = believed == fault_name and design is plant
        self.delay, self.rates = int(detection_delay), bool(rates)
        check_prediction_growth(plant.A, (params or {}).get("N") or plant.defaults.N)
        self.ctl = make_controller(controller, design, bel, **(params or {}))
        self.simulated = False  # True: a dynamic scheme estimated by simulation only (see _simulation_only)
        if not is_estimable(self.ctl) and getattr(self.ctl, "simulation_estimable", False):
            self._simulation_only(plant, fault, controller, params, max_steps)
            return
        if not is_estimable(self.ctl):  # the controller declares its capabilities (controllers.Estimable)
            reason = getattr(self.ctl, "not_estimable_reason", "no fixed admissible set of virtual controls, "
                             "or no affine law near the origin")
            raise ControllerError(f"controller {controller!r} cannot be used by the estimator: {reason}; "
                                  f"estimable controllers: {', '.join(estimable_controllers())}")
        law = near_origin_law(self.ctl)  # x+ = A_cl x + a_cl near the origin, settling at law.x_eq
        if self.knows and relative_offset(law.x_eq, *self.ctl.free_region()) > OFFSET_TOL:
            # the loop settles at an offset: nothing reaches the origin (an offset below OFFSET_TOL of the
            # free region's extent, e.g. the 1/gamma residual of the qp allocator, counts as convergence to
            # x_eq, certified by law's region; relative, so the verdict does not depend on the plant's units)
            raise FaultError(f"controller {controller!r} under fault {fault_name!r} does not have the origin "
                             f"as an equilibrium (its law near the origin settles at an offset of "
                             f"{np.abs(law.x_eq).max():.3g}; e.g. the naive u'Ru target with a stuck "
                             "actuator): its domain of attraction of the origin is empty")
        self.status: str | None = None  # NO_EQUILIBRIUM / NO_CERTIFICATE: no radius can be certified
        self.reason = ""
        self.certified = getattr(self.ctl, "max_iter", None) is None  # budgeted solves: simulation only
        self.max_steps = max_steps
        self.plant_step = ps = PlantStep.of(plant, fault)  # the true plant: x+ = A x + G u + a
        self.lo, self.hi = ps.lo, ps.hi
        if self.knows and not self.rates:
            self.ncr_final = null_controllable_region(plant.A, plant.Bv, self.ctl.v_range)
            self.cert = TerminalCertificate(law.A_cl, law.Gx, law.lo, law.hi)
            self.lcert = None
        else:
            v_range = self.ctl.v_range if self.knows else ps.v_range
            self.ncr_final = null_controllable_region(plant.A, plant.Bv, v_range)
            self.lcert = LoopCertificate(self.ctl, plant, ps, self.knows, self.rates, law)
            self.cert, self.status, self.reason = self.lcert.cert, self.lcert.status, self.lcert.reason
        # the bracket's bound and the divergence test of the first K samples: a bound for every controller
        # once another design may act (the delay) or the controller's own admissible set is not the plant's
        self.ncr: NullControllableRegion = self.ncr_final
        if self.delay > 0 and self.knows:
            self.ncr = null_controllable_region(plant.A, plant.Bv, ps.v_range)
        self.ctl0 = None
        if self.delay > 0:
            nominal = nominal_condition(design)
            self.ctl0 = self.ctl if nominal is bel else make_controller(controller, design, nominal,
                                                                        **(params or {}))
        self.fused = None
        if _fusable(self.ctl) and not self.rates and self.cert is not None:
            # the MPC step as one mat-vec per active set (doa.loop.fastloop), after the delay
            self.fused = FusedLoop(ps, self.ctl, self.ncr_final, self.cert)

    def _simulation_only(self, plant: Plant, fault, controller: str, params, max_steps: int) -> None:
        """Set up a dynamic scheme (law depending on ``u(t-1)``: dynamic FCA, dynamic QP) for simulation only.

        Divergence is still certified, by the NCR of the TRUE attainable set (a bound for every controller);
        convergence is a simulation verdict (``|x|_inf <= SIM_ZERO |x0|_inf``), so the rays are
        ``ok_simulated``.  Runs are step by step, with ``u(t-1)`` passed to the controller.
        """
        self.simulated, self.certified = True, False
        self.status, self.reason = None, ""
        self.max_steps = max_steps
        self.plant_step = ps = PlantStep.of(plant, fault)
        self.lo, self.hi = ps.lo, ps.hi
        self.ncr_final = self.ncr = null_controllable_region(plant.A, plant.Bv, ps.v_range)
        self.cert = self.lcert = self.fused = None
        self.ctl0 = None
        if self.delay > 0:
            self.ctl0 = make_controller(controller, self.design, nominal_condition(self.design),
                                        **(params or {}))

    def run(self, x0: np.ndarray, budget: int | None = None) -> tuple[str, int]:
        """Simulate from ``x0`` until certain; return ``(outcome, QP steps taken)``."""
        budget = self.max_steps if budget is None else budget
        if self.fused is not None:
            if self.delay == 0:
                out = self.fused.run(x0, budget)
                self.x_end, self.u_end = (self.fused.x_end if out[0] == UNDECIDED else None), None
                return out
            out, t, x = self.run_delay(x0, min(self.delay, budget))
            if out is not None:
                return out, t
            if t == budget:
                self.x_end, self.u_end = x, None
                return (DIVERGED if self.ncr.left(x) else UNDECIDED), t
            out, steps = self.fused.run(x, budget - t)
            self.x_end, self.u_end = (self.fused.x_end if out == UNDECIDED else None), None
            return out, steps + t
        return self.run_steps(x0, budget)

    def run_delay(self, x0: np.ndarray, steps: int) -> tuple[str | None, int, np.ndarray]:
        """Run the first ``steps`` samples under the ``none`` design: ``(outcome or None, steps, x)``.

        Only divergence (from the true attainable set) can be certain here: the final loop's terminal set is
        not invariant for the design acting now.
        """
        ps, ctl, ncr = self.plant_step, self.ctl0, self.ncr
        x = np.array(x0, dtype=float)
        for t in range(steps):
            if ncr.left(x):
                return DIVERGED, t, x
            mv = ctl.step(x)
            if mv.status != SOLVED:
                return mv.status, t + 1, x
            x = ps.next(x, ps.clip(mv.u))
        return None, steps, x

    def run_steps(self, x0: np.ndarray, budget: int | None = None) -> tuple[str, int]:
        """:meth:`run` one ``controller.step`` at a time (any controller; the reference for the fused loop).

        The detection delay, rate limits and solver budgets run here too.
        """
        ps, cert = self.plant_step, self.cert
        lo, hi = self.lo, self.hi
        x = np.array(x0, dtype=float)
        budget = self.max_steps if budget is None else budget
        K, rates, lcert = self.delay, self.rates, self.lcert
        ctl, ncr = (self.ctl0, self.ncr) if K > 0 else (self.ctl, self.ncr_final)
        u_prev = self.fault.origin_command()  # u(-1): the actuators at rest
        sim_only = not self.certified and cert is not None
        zero = SIM_ZERO * max(float(np.abs(x).max()), 1e-300)
        simulated = self.simulated
        next_try = 0  # roll-out attempts back off after a failure
        wait = 1
        for t in range(budget):
            if t == K and K > 0:
                ctl, ncr = self.ctl, self.ncr_final
            if ncr.left(x):
                return DIVERGED, t
            if sim_only:
                if t >= K and float(x @ cert.P @ x) <= SIM_CONVERGED * cert.gamma:
                    return CONVERGED, t
            elif cert is not None and t >= K and t >= next_try and cert.in_free(x) and \
                    (lcert is None or lcert.rate_ok(x, u_prev)):
                ok, _ = cert.certifies(x)
                if ok:
                    return CONVERGED, t
                next_try, wait = t + wait, wait * 2
            if simulated:  # a dynamic scheme: converged by simulation, u(t-1) passed to the controller
                if t >= K and np.abs(x).max() <= zero:
                    return CONVERGED, t
                mv = ctl.step(x, u_prev)
            else:
                mv = ctl.step(x)
            if mv.status != SOLVED:
                return mv.status, t + 1
            if rates:
                lo, hi = self.fault.bounds(u_prev, self.plant.Ts)
            u = np.minimum(np.maximum(mv.u, lo), hi)
            x = ps.next(x, u)
            u_prev = u
        self.x_end, self.u_end = x, u_prev
        if ncr.left(x):
            return DIVERGED, budget
        return UNDECIDED, budget

    def orbit(self, x0: np.ndarray, steps: int, u_prev: np.ndarray | None = None) -> tuple[str, np.ndarray]:
        """Up to ``steps`` states from ``x0`` (one ``controller.step`` each), stopping at a certificate.

        The loop after the detection delay (the final design, its NCR), with the rate limits from
        ``u_prev`` when the loop has them.  Returns ``(outcome, X)``: ``converged`` when a state is in the
        terminal ellipsoid (invariant, inside ``X_free``), ``diverged`` when one left the NCR, a solver
        status, else ``undecided``; ``X`` (T, n) the states before that.
        """
        ps, ctl, cert, ncr = self.plant_step, self.ctl, self.cert, self.ncr_final
        lo, hi = self.lo, self.hi
        if self.rates and u_prev is None:
            u_prev = self.fault.origin_command()
        x = np.array(x0, dtype=float)
        X = np.empty((steps, x.size))
        for t in range(steps):
            if ncr.left(x):
                return DIVERGED, X[:t]
            if cert.in_ellipsoid(x) and (self.lcert is None or self.lcert.rate_ok(x, u_prev)):
                return CONVERGED, X[:t]
            X[t] = x
            mv = ctl.step(x)
            if mv.status != SOLVED:
                return mv.status, X[: t + 1]
            if self.rates:
                lo, hi = self.fault.bounds(u_prev, self.plant.Ts)
            u = np.minimum(np.maximum(mv.u, lo), hi)
            x = ps.next(x, u)
            u_prev = u
        return UNDECIDED, X

    def classify(self, band: bool = True, steps: int = ORBIT_WINDOW) -> tuple[str, int]:
        """Continue the last undecided run for ``steps`` steps and classify it (:mod:`doa.loop.orbits`).

        Returns ``(outcome, steps taken)``: ``converged``/``diverged`` if a certificate is met on the way,
        ``bounded`` for a recurrent (or, with ``band``, trendless) orbit, else ``undecided``.
        """
        if self.cert is None:  # simulation-only loop: no terminal set to classify an orbit against
            return UNDECIDED, 0
        out, X = self.orbit(self.x_end, steps, self.u_end)
        if out != UNDECIDED:
            return out, len(X)
        V = np.einsum("ij,jk,ik->i", X, self.cert.P, X) / self.cert.gamma
        return classify_orbit(X, V, band), steps


def _fusable(ctl) -> bool:
    """Whether ``ctl`` is an MPC whose step is exactly ``u = E z + e0`` of its condensed QP (no budget)."""
    return (isinstance(ctl, MPCController) and type(ctl).step is MPCController.step
            and getattr(ctl, "max_iter", None) is None
            and isinstance(getattr(ctl, "qp", None), CondensedMPC) and hasattr(ctl.qp, "cache"))


