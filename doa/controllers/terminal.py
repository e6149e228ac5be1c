"""MPC with terminal ingredients: ``fca-terminal`` and ``standard-terminal`` (docs/theory.md §14).

The textbook stabilising MPC (Mayne et al. 2000) on the same decision variables as ``fca`` and ``standard``:

* terminal cost ``x_N' P x_N`` with ``P`` the LQ Riccati solution of the model the MPC predicts with
  (stage cost ``x'C'QCx + δ'Rδ``; the paper's cost weighs ``y_1..y_N``, here ``y_N'Qy_N`` becomes
  ``x_N'Px_N``), so the unconstrained first move is the LQ law ``δ = K x``;
* terminal set ``x_N in O_inf``: the maximal admissible set of that LQ law under the controller's own
  constraints (the feasible region for ``fca``, the actuator box for ``standard``;
  :func:`doa.controllers.invariant.maximal_admissible_set`).

Then feasibility is recursive and every feasible state converges: the domain of attraction is the feasible
set ``X_N``, a polytope (:func:`feasibility_radius` gives its radius along a ray by one LP). Outside it the
QP is infeasible; a step there returns the outcome :data:`~doa.core.outcomes.INFEASIBLE` (checked by a
phase-one LP, never an exception). The decision variable is the deviation ``δ`` from the steady command
(``v`` for ``fca``; ``u_h - u*`` for ``standard``), so the origin is the LQ law's equilibrium; reference
tracking is not offered (the variants regulate to the origin). The terminal constraint depends on the state,
so these QPs are solved by piqp every step (the exact active-set cache of :mod:`doa.qp.fastqp` assumes
constant bounds): estimates are slower than for ``fca``/``standard``.
"""

from __future__ import annotations

import numpy as np

from doa.controllers.invariant import lq_terminal, maximal_admissible_set
from doa.controllers.mpc import FCAMPC, StandardMPC
from doa.controllers.protocols import Move, register
from doa.core.errors import ControllerError, FaultError
from doa.core.outcomes import INFEASIBLE, SOLVED
from doa.qp.backend import make_backend

FEAS_TOL = 1e-9  # a state whose QP constraints can be met to this (relative) violation counts as feasible
# relative CPU of a ray for the pool's cost model (fca = 1): the terminal QP is solved by piqp every step
RAY_COST_TERMINAL = 4.0


def predictions(A: np.ndarray, Bz: np.ndarray, N: int) -> tuple[np.ndarray, np.ndarray]:
    """``X = Phi x0 + Gamma δ``: stacked states ``x_1..x_N`` (``Phi`` (N n, n), ``Gamma`` (N n, N p))."""
    n, p = Bz.shape
    Phi = np.zeros((N * n, n))
    Gam = np.zeros((N * n, N * p))
    Ap = np.eye(n)
    for j in range(N):
        if j:
            Gam[j * n:(j + 1) * n, : j * p] = A @ Gam[(j - 1) * n:j * n, : j * p]
        Gam[j * n:(j + 1) * n, j * p:(j + 1) * p] = Bz
        Ap = A @ Ap
        Phi[j * n:(j + 1) * n] = Ap
    return Phi, Gam


class TerminalQP:
    """``min ½δ'Hδ + (Lx x)'δ`` s.t. ``lo <= G δ <= hi``, ``Gt δ <= ht - Tx x`` (terminal set), by piqp."""

    def __init__(self, H, Lx, G, lo, hi, Gt, ht, Tx, eps: float = 1e-12):
        self.H, self.Lx, self.G, self.lo, self.hi = H, Lx, G, lo, hi
        self.Gt, self.ht, self.Tx = Gt, ht, Tx
        self.Kz = -np.linalg.solve(H, Lx)  # unconstrained minimiser δ = Kz x
        self.kz = np.zeros(H.shape[0])
        self.Gall = np.vstack([G, Gt])
        self.lo_all = np.concatenate([lo, np.full(len(ht), -np.inf)])
        self.solver = make_backend("piqp", eps)
        self.solver.setup(H, np.zeros(H.shape[0]), G=self.Gall, lo=self.lo_all, hi=np.concatenate([hi, ht]))

    def solve(self, x: np.ndarray) -> tuple[np.ndarray, str]:
        """Optimal ``δ`` at ``x``: status ``solved``, ``infeasible`` (phase-one LP) or ``solver_failed:*``."""
        hu = np.concatenate([self.hi, self.ht - self.Tx @ x])
        self.solver.update(c=self.Lx @ x, hi=hu)
        res = self.solver.solve()
        if res.status == SOLVED:
            return res.x, SOLVED
        viol = self.violation(x)
        scale = 1.0 + float(np.abs(hu).max())
        if viol > FEAS_TOL * scale:
            return np.zeros(self.H.shape[0]), INFEASIBLE
        # feasible to rounding (a state on the boundary of X_N): solve with the bounds widened by it
        s = 2.0 * viol + 1e-14 * scale
        self.solver.update(lo=self.lo_all - s, hi=hu + s)
        res = self.solver.solve()
        self.solver.update(lo=self.lo_all)
        if res.status == SOLVED:
            return res.x, SOLVED
        # piqp ran out of iterations on a state this close to the boundary of X_N (its feasible moves form a
        # sliver: ADMIRE, elevon stuck, 2e-5 below the LP radius): the active-set solver DAQP answers exactly
        return self._active_set(x, self.lo_all - s, hu + s)

    def _active_set(self, x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, str]:
        """Solve the QP at ``x`` with the row bounds ``lo``, ``hi`` by DAQP (exact on its working set)."""
        from doa.qp.daqp_backend import DaqpBackend

        qp = DaqpBackend(max_iter=10 * self.H.shape[0] + 1000)
        qp.setup(self.H, self.Lx @ x, G=self.Gall, lo=lo, hi=hi)
        res = qp.solve()
        return res.x, res.status

    def violation(self, x: np.ndarray) -> float:
        """Smallest uniform violation ``t >= 0`` of the constraints at ``x`` (phase-one LP, HiGHS)."""
        from scipy.optimize import linprog

        nz = self.H.shape[0]
        A = np.vstack([self.G, -self.G, self.Gt])
        b = np.concatenate([self.hi, -self.lo, self.ht - self.Tx @ x])
        fin = np.isfinite(b)
        A, b = A[fin], b[fin]
        res = linprog(np.r_[np.zeros(nz), 1.0], A_ub=np.hstack([A, -np.ones((len(b), 1))]), b_ub=b,
                      bounds=[(None, None)] * nz + [(0, None)], method="highs")
        return float(res.x[-1]) if res.status == 0 else np.inf


def feasibility_radius(ctl, d: np.ndarray, r_cap: float = 1e6) -> float:
    """Largest ``r`` with ``r d`` in a terminal MPC's feasible set (one LP in ``(r, δ)``, up to ``r_cap``)."""
    from scipy.optimize import linprog

    qp = ctl.qp
    nz = qp.H.shape[0]
    # G δ <= hi, -G δ <= -lo, Gt δ + r Tx d <= ht
    zero = np.zeros((len(qp.hi), 1))
    A = np.vstack([np.hstack([qp.G, zero]), np.hstack([-qp.G, zero]),
                   np.hstack([qp.Gt, (qp.Tx @ d)[:, None]])])
    b = np.concatenate([qp.hi, -qp.lo, qp.ht])
    res = linprog(np.r_[np.zeros(nz), -1.0], A_ub=A, b_ub=b, bounds=[(None, None)] * nz + [(0, r_cap)],
                  method="highs")
    if res.status != 0:
        raise ControllerError(f"feasibility radius: the LP failed ({res.message})")
    return float(res.x[-1])


class TerminalMPC:
    """Shared build of the terminal variants; subclasses give ``Bz``, the constraints and the command map."""

    estimable = True
    max_iter = None

    def _terminal(self, plant, Bz, Gc, lo_c, hi_c, Q, R, N, E, e0, Beff):
        """Build the terminal QP of ``x+ = A x + B_v Bz δ``, ``lo_c <= Gc δ_j <= hi_c``, ``u = E δ + e0``."""
        A, n = plant.A, plant.n
        Bx = plant.Bv @ Bz
        Qx = plant.C.T @ Q @ plant.C
        self.P_f, self.K_lq = lq_terminal(A, Bx, Qx, R)
        self.Hf, self.hf, self.determination = maximal_admissible_set(A + Bx @ self.K_lq, Gc @ self.K_lq,
                                                                      lo_c, hi_c)
        Phi, Gam = predictions(A, Bx, N)
        Qb = np.kron(np.eye(N), Qx)
        Qb[-n:, -n:] = self.P_f
        GQ = Gam.T @ Qb
        H = GQ @ Gam + np.kron(np.eye(N), R)
        H = 0.5 * (H + H.T)
        Gt = self.Hf @ Gam[-n:]
        self.qp = TerminalQP(H, GQ @ Phi, np.kron(np.eye(N), Gc), np.tile(lo_c, N), np.tile(hi_c, N),
                             Gt, self.hf, self.Hf @ Phi[-n:])
        self.plant, self.E, self.e0, self.N_pred = plant, E, e0, N
        self.Ku = E @ self.qp.Kz
        self.ku = np.asarray(e0, dtype=float)
        self.A_cl = A + plant.Bv @ Beff @ self.Ku
        self.a_cl = plant.Bv @ (Beff @ self.ku)
        if np.abs(self.a_cl).max() > 1e-10:
            raise FaultError(f"{self.name}: the steady command does not hold the origin (offset "
                             f"{np.abs(self.a_cl).max():.3g}): no terminal set at the origin")

    def step(self, x: np.ndarray, u_prev: np.ndarray | None = None, ref: np.ndarray | None = None) -> Move:
        """Solve the terminal QP at ``x``; outside the feasible set the status is ``infeasible``."""
        if ref is not None:
            raise ControllerError(f"controller {self.name!r} regulates to the origin: no output reference")
        z, status = self.qp.solve(x)
        u = self.E @ z + self.e0
        return Move(self.v_d_of(z, u), u, status)

    def free_region(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """States where the unconstrained plan (the LQ law's) meets every constraint, terminal rows too."""
        qp = self.qp
        Gx = np.vstack([qp.G @ qp.Kz, qp.Gt @ qp.Kz + qp.Tx])
        return Gx, qp.lo_all, np.concatenate([qp.hi, qp.ht])


@register("fca-terminal", label="FCA-MPC, terminal set", color="tab:cyan", ray_cost=RAY_COST_TERMINAL,
          sweep={"N": int, "Q_scale": float, "R_scale": float, "W_p": "json"})
class FCATerminalMPC(TerminalMPC):
    """FCA-MPC with the LQ terminal cost and the maximal admissible set of the LQ law in the feasible region.

    Parameters as for ``fca`` (N, Q_scale, R_scale, W_p, Q, R); no solver budget.
    """

    def __init__(self, plant, fault, N: int | None = None, Q_scale: float = 1.0, R_scale: float = 1.0,
                 W_p: np.ndarray | None = None, Q: np.ndarray | None = None, R: np.ndarray | None = None):
        base = FCAMPC(plant, fault, N, Q_scale, R_scale, W_p, Q, R)
        self.base, self.alloc, self.region, self.B, self.N = base, base.alloc, base.region, base.B, base.N
        df = plant.defaults
        Qm = Q_scale * (df.Q if Q is None else np.asarray(Q, dtype=float))
        Rm = R_scale * (df.R_v if R is None else np.asarray(R, dtype=float))
        h = self.alloc.healthy
        self._terminal(plant, np.eye(plant.d), self.alloc.F[h], self.alloc.lo[h] - self.alloc.u0[h],
                       self.alloc.hi[h] - self.alloc.u0[h], Qm, Rm, self.N, base.E, base.e0, self.B)

    def v_d_of(self, z, u):
        """Return the first predicted virtual control."""
        return z[: self.plant.d]

    def v_range(self, c):
        """``(min, max)`` of ``c'v`` over the feasible region."""
        return self.base.v_range(c)


@register("standard-terminal", label="standard MPC, terminal set", color="tab:orange",
          ray_cost=RAY_COST_TERMINAL, sweep={"N": int, "Q_scale": float, "R_scale": float})
class StandardTerminalMPC(TerminalMPC):
    """Standard MPC (steady-state target) with the LQ terminal cost and the LQ law's maximal admissible set.

    Parameters as for ``standard`` (N, Q_scale, R_scale, Q, R); the target is always the steady one.
    """

    def __init__(self, plant, fault, N: int | None = None, Q_scale: float = 1.0, R_scale: float = 1.0,
                 Q: np.ndarray | None = None, R: np.ndarray | None = None):
        base = StandardMPC(plant, fault, N, Q_scale, R_scale, "steady", Q, R)
        self.base, self.B, self.N, self.healthy = base, base.B, base.N, base.healthy
        df = plant.defaults
        h = base.healthy
        Qm = Q_scale * (df.Q if Q is None else np.asarray(Q, dtype=float))
        Rm = R_scale * (df.R_u if R is None else np.asarray(R, dtype=float))[np.ix_(h, h)]
        mh = int(h.sum())
        e0 = base.e0 + base.E[:, :mh] @ base.u_star
        self._terminal(plant, self.B[:, h], np.eye(mh), base.lo_h - base.u_star, base.hi_h - base.u_star,
                       Qm, Rm, self.N, base.E, e0, self.B)

    def v_d_of(self, z, u):
        """Return ``B u``."""
        return self.B @ u

    def v_range(self, c):
        """``(min, max)`` of ``c'v`` over the attainable set."""
        return self.base.v_range(c)


__all__ = ["FCATerminalMPC", "StandardTerminalMPC", "TerminalQP", "feasibility_radius", "predictions"]
