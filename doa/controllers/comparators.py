"""The paper's comparison schemes (§3.2, §4.1, §4.2) as controllers of the common protocol.

* ``unconstrained`` — MPC in the virtual-control space with no constraints (its first move is the linear
  law ``v_d = K x + K_w W``), followed by an optimisation allocator from :mod:`doa.controllers.allocators`:
  ``qp`` (QCAT WLS, Example 1) or ``dynamic-qp`` (Härkegård 2004, Example 2).  The allocator sees the current
  actuator box (position limits, stuck actuators pinned, and for ``dynamic-qp`` the rate limits of eq. 9)
  and the current effectiveness ``B(x)``; where ``v_d`` is not attainable it returns the least-violation
  ``u`` and the produced ``B u`` differs from ``v_d``.
* ``dynamic-fca`` — dynamic FCA-MPC (eq. 24-26): ``W_p = diag(r̄)⁻¹``, ``u_d = u(t-1)``; every step the
  feasible region ``lo' - u_p <= F v <= hi' - u_p`` is rebuilt from the current bounds of eq. 9,
  ``u_p = (I - F B) u(t-1)`` and ``F`` of the current ``B(x)``, and imposed on all N predicted moves (the
  paper's approximation); then ``u = u_p + F v_d``, so ``B(x) u = v_d`` exactly.
"""

from __future__ import annotations

import math

import numpy as np

from doa.controllers.allocation import Allocator, build_allocator
from doa.controllers.allocators import QPAllocator, make_allocator
from doa.controllers.base import condensed_cost
from doa.controllers.mpc import check_mpc_params
from doa.controllers.protocols import Move, register
from doa.core.errors import DoaError
from doa.plant.model import Fault, Plant
from doa.plant.step import PlantStep
from doa.qp.backend import make_backend


def _weights(plant: Plant, Q, R):
    df = plant.defaults
    Q = df.Q if Q is None else np.asarray(Q, dtype=float)
    R = df.R_v if R is None else np.asarray(R, dtype=float)
    return Q, R


def _condensed(plant: Plant, N: int, Q: np.ndarray, R: np.ndarray):
    """Hessian ``P`` (N d, N d) and linear terms ``Lx`` (N d, n), ``Lw`` (N d, N k) of eq. 19 with v* = 0."""
    cost = condensed_cost(plant, plant.Bv, Q, R, N)
    return cost.P, cost.Lx, cost.Lw


def dynamic_allocator(plant: Plant, fault: Fault, x: np.ndarray, u_prev: np.ndarray, lo: np.ndarray,
                      hi: np.ndarray, W_p: np.ndarray) -> Allocator:
    """Build the dynamic-FCA allocator at one sample (eq. 11, 24, 25): ``u = (I - F B) u(t-1) + F v``.

    ``B = B(x)`` (eq. 31 for the planar robot), ``F`` its ``W_p``-weighted pseudo-inverse, bounds
    ``lo``/``hi`` the current ones of eq. 9.  ``region()`` is the dynamic feasible region of eq. 25 (Fig. 9).
    """
    return build_allocator(plant.B_at(x), fault, W_p, u_d=u_prev, lo=lo, hi=hi, check_origin=False)


def rate_weight(plant: Plant, fault: Fault, W_p=None) -> np.ndarray:
    """``W_p`` of eq. 24, ``diag(r̄)⁻¹`` (or the given one), shape (m, m)."""
    if W_p is not None:
        return np.asarray(W_p, dtype=float)
    if fault.rate is None:
        raise DoaError(f"dynamic-fca needs rate limits: fault {fault.name!r} of plant {plant.name!r} "
                       f"has none (field 'limits.rate'), expected a vector of {plant.m} positive rates")
    return np.diag(1.0 / fault.rate)


@register("unconstrained", label="unconstrained MPC + QP", color="tab:green",
          sweep={"N": int, "Q_scale": float, "R_scale": float})
class UnconstrainedMPC:
    """Unconstrained MPC in the virtual-control space plus an optimisation allocator.

    Parameters
    ----------
    plant, fault : the plant and its actuator condition
    allocator : ``"qp"`` (default) or ``"dynamic-qp"``
    N : horizon (default: the plant's); Q_scale, R_scale : multiply Q and R
    Q (k, k), R (d, d): weights (default: the plant's Q and R_v)
    rates : fold the rate limits of eq. 9 into the allocator's box (default: only for ``dynamic-qp``)
    allocator_params : dict passed to the allocator (``gamma``, ``W_u``, ``W_v``, ``W_1``, ``W_2``, ``S``)

    Estimable (:class:`~doa.controllers.protocols.Estimable`) with the static ``qp`` allocator (finite
    ``gamma``, no rate limits) on a constant ``B``: its admissible set is the attainable set
    ``{B_eff u : u in the pinned box}``; near the origin the allocator is the affine map ``u = Mv v + m0`` of
    :func:`doa.controllers.allocators.unsaturated_map`, so ``x+ = (A + B_v B_eff Mv K) x + B_v B_eff m0``
    wherever ``Mv K x + m0`` is inside the box (the MPC itself has no constraint; only the allocation
    saturates).
    """

    estimable = True
    simulation_estimable = False  # True on an instance with the dynamic-qp allocator (simulation only)

    def __init__(self, plant: Plant, fault: Fault, allocator: str = "qp", N: int | None = None,
                 Q_scale: float = 1.0, R_scale: float = 1.0, Q=None, R=None, rates: bool | None = None,
                 allocator_params: dict | None = None):
        check_mpc_params(N, Q_scale, R_scale)
        self.plant, self.fault = plant, fault
        self.N = plant.defaults.N if N is None else int(N)
        Q, R = _weights(plant, Q, R)
        P, Lx, Lw = _condensed(plant, self.N, Q_scale * Q, R_scale * R)
        d = plant.d
        # first move of the unconstrained minimiser z = -P⁻¹(Lx x + Lw W)
        self.K = -np.linalg.solve(P, Lx)[:d]
        self.Kw = -np.linalg.solve(P, Lw)[:d]
        params = dict(allocator_params or {})
        if allocator == "dynamic-qp" and fault.rate is not None:
            params.setdefault("rate", fault.rate)
        self.allocator = make_allocator(allocator, plant.m, d, **params)
        self.rates = self.allocator.dynamic if rates is None else bool(rates)
        self._near_origin_law(allocator)

    def _near_origin_law(self, allocator: str) -> None:
        """Set ``estimable`` (with ``not_estimable_reason``), ``A_cl``, ``a_cl`` and the free region."""
        plant, fault = self.plant, self.fault
        reason = None
        if not isinstance(self.allocator, QPAllocator):
            reason = (f"its allocator {allocator!r} depends on u(t-1) (only the static 'qp' allocator has a "
                      "fixed law)")
        elif math.isinf(self.allocator.gamma):
            reason = "the sequential qp allocator (gamma = inf) has no single affine law near the origin"
        elif self.rates:
            reason = "its allocator box follows the rate limits of eq. 9 (the estimator's are static)"
        elif plant.motors is not None:
            reason = "the plant's effectiveness B(x) depends on the state"
        self.estimable = reason is None
        self.simulation_estimable = bool(getattr(self.allocator, "dynamic", False))  # law depends on u(t-1)
        self.A_cl = self.a_cl = None
        if reason is not None:
            self.not_estimable_reason = reason
            return
        step = PlantStep.of(plant, fault)  # the design model: x+ = A x + G u + a
        lo, hi = step.lo, step.hi
        Mv, m0, free = self.allocator.unsaturated_map(step.B, lo, hi)
        MK = Mv @ self.K  # u = MK x + m0 while no bound is active
        self.A_cl, self.a_cl = step.fused(MK, m0)
        self.u_map = (MK, m0)
        self._free = (MK[free], lo[free] - m0[free], hi[free] - m0[free])
        self._step = step

    def step(self, x: np.ndarray, u_prev: np.ndarray | None = None, ref: np.ndarray | None = None) -> Move:
        """``v_d = K x (+ K_w ref)``, then allocate inside the current box with ``B(x)``."""
        v_d = self.K @ x
        if ref is not None:
            v_d = v_d + self.Kw @ ref
        lo, hi = self.fault.bounds(u_prev, self.plant.Ts, self.rates)
        u, status = self.allocator.allocate(self.fault.B_eff(self.plant.B_at(x)), v_d, lo, hi, u_prev)
        return Move(v_d, u, status)

    def v_range(self, c: np.ndarray) -> tuple[float, float]:
        """Return ``(min, max)`` of ``c'v`` over the attainable set ``{B_eff u : u in the pinned box}``."""
        return self._step.v_range(c)

    def free_region(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``X_free``: states where the allocation ``MK x + m0`` of ``v = K x`` meets every actuator bound."""
        return self._free


@register("dynamic-fca", label="dynamic FCA-MPC", sweep={"N": int, "W_p": "json"})
class DynamicFCAMPC:
    """Dynamic FCA-MPC (eq. 24-26) with the feasible region rebuilt every sample.

    Parameters
    ----------
    plant, fault : the plant and its actuator condition (rate limits required unless ``W_p`` is given)
    N : horizon; Q (k, k), R (d, d): weights (default: the plant's Q and R_v)
    W_p : (m, m) allocation weight (default ``diag(r̄)⁻¹``, eq. 24)
    eps : the QP backend's tolerance (piqp ``eps_abs``)

    Its law depends on ``u(t-1)``, so the estimator treats it by simulation only (``simulation_estimable``:
    divergence certified by the true attainable set, convergence simulated; rows ``ok_simulated``).
    """

    simulation_estimable = True

    def __init__(self, plant: Plant, fault: Fault, N: int | None = None, Q=None, R=None, W_p=None,
                 eps: float = 1e-10):
        self.plant, self.fault = plant, fault
        self.N = N or plant.defaults.N
        self.W_p = rate_weight(plant, fault, W_p)
        Q, R = _weights(plant, Q, R)
        self.P, self.Lx, self.Lw = _condensed(plant, self.N, Q, R)
        self.eps = eps
        self.solver = None
        self.alloc: Allocator | None = None  # the allocator of the last step

    def _solve(self, c, G, lo, hi) -> tuple[np.ndarray, str]:
        if self.solver is None or self.solver_rows != G.shape[0]:
            s = make_backend("piqp", self.eps, 500)
            s.setup(self.P, c, G=G, lo=lo, hi=hi)
            self.solver, self.solver_rows = s, G.shape[0]
        else:
            self.solver.update(c=c, G=G, lo=lo, hi=hi)
        r = self.solver.solve()
        return r.x, r.status

    def step(self, x: np.ndarray, u_prev: np.ndarray | None = None, ref: np.ndarray | None = None) -> Move:
        """Rebuild the region of eq. 25 at ``(x, u_prev)``, solve eq. 26, allocate with eq. 11."""
        plant, fault = self.plant, self.fault
        if u_prev is None:
            u_prev = np.clip(np.zeros(plant.m), fault.lo, fault.hi)
        lo, hi = fault.bounds(u_prev, plant.Ts, True)
        alloc = dynamic_allocator(plant, fault, x, u_prev, lo, hi, self.W_p)
        self.alloc = alloc
        h = alloc.healthy
        G = np.kron(np.eye(self.N), alloc.F[h])
        glo = np.tile(alloc.lo[h] - alloc.u0[h], self.N)
        ghi = np.tile(alloc.hi[h] - alloc.u0[h], self.N)
        c = self.Lx @ x
        if ref is not None:
            c = c + self.Lw @ ref
        z, status = self._solve(np.ascontiguousarray(c), G, glo, ghi)
        v_d = z[: plant.d]
        return Move(v_d, alloc.allocate(v_d), status)


__all__ = ["UnconstrainedMPC", "DynamicFCAMPC", "dynamic_allocator", "rate_weight"]
