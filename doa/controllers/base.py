"""The condensed MPC quadratic program shared by the MPC controllers (one builder, one solver).

:func:`condensed_cost` condenses the output-regulation cost of eq. 16 over a horizon; :func:`condense`
adds the constraints and returns a :class:`CondensedMPC` on a QP backend (:mod:`doa.qp.backend`, piqp by
default) with its exact active-set cache (:mod:`doa.qp.fastqp`).  The controller protocol and registry are in
:mod:`doa.controllers.protocols`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from doa.controllers.protocols import Move, controller_names, make_controller, register  # noqa: F401  (re-exported)
from doa.core.outcomes import SOLVED
from doa.plant.model import Plant
from doa.qp.backend import make_backend
from doa.qp.fastqp import ActiveSetCache


def prediction(A: np.ndarray, Bin: np.ndarray, C: np.ndarray, N: int, w: np.ndarray | None = None):
    """Stacked output predictions ``Y = H x0 + S Z + y_w`` over ``j = 1..N`` (paper eq. 18).

    Parameters
    ----------
    A : (n, n); Bin : (n, p) input matrix of the decision variable; C : (k, n); N : horizon
    w : (n,), optional
        Constant additive input to the state equation (e.g. ``B_v v_st`` of a stuck actuator).

    Returns
    -------
    H : (N k, n), S : (N k, N p), y_w : (N k,)
    """
    n, p = Bin.shape
    k = C.shape[0]
    H = np.zeros((N * k, n))
    S = np.zeros((N * k, N * p))
    y_w = np.zeros(N * k)
    Apow = np.eye(n)
    CAB = []  # C A^j Bin, j = 0..N-1
    xw = np.zeros(n)
    for j in range(N):
        CAB.append(C @ Apow @ Bin)
        if w is not None:
            xw = A @ xw + w
            y_w[j * k:(j + 1) * k] = C @ xw
        Apow = A @ Apow
        H[j * k:(j + 1) * k] = C @ Apow
    for j in range(N):
        for i in range(j + 1):
            S[j * k:(j + 1) * k, i * p:(i + 1) * p] = CAB[j - i]
    return H, S, y_w


@dataclass(eq=False)
class CondensedMPC:
    """``min_z ½ z'Pz + (Lx x + c0)'z`` subject to ``lo <= G z <= hi`` (or box bounds), on a QP backend.

    Built once.  A step first tries the exact solution of a cached active set (:mod:`doa.qp.fastqp`); only
    when none checks is the backend called (set up once, linear term updated) and its active set cached.

    Attributes
    ----------
    P : (N p, N p) Hessian ``S'Q̄S + R̄``; Lx : (N p, n); c0 : (N p,)
    Lw : (N p, N k) or None, the linear term of a stacked output reference ``W`` (``c += Lw W``)
    G : (q, N p) or None (then ``lo``/``hi`` are box bounds on z); lo, hi : (q,) or (N p,)
    """

    P: np.ndarray
    Lx: np.ndarray
    c0: np.ndarray
    G: np.ndarray | None
    lo: np.ndarray
    hi: np.ndarray
    Lw: np.ndarray | None = None
    eps: float = 1e-12  # the backend's tolerance (piqp eps_abs; eps_rel = eps * 1e-2)
    max_iter: int | None = None  # the backend's iteration limit (None: 500); a budget for solve_budget

    def __post_init__(self):
        self.solver = make_backend("piqp", self.eps, 500 if self.max_iter is None else int(self.max_iter))
        if self.G is None:
            self.solver.setup(self.P, self.c0, box_lo=self.lo, box_hi=self.hi)
        else:
            self.solver.setup(self.P, self.c0, G=self.G, lo=self.lo, hi=self.hi)
        # exact explicit solutions per active set (doa.qp.fastqp); the backend only where no cached set checks
        self.cache = ActiveSetCache(self.P, self.Lx, self.c0, self.G, self.lo, self.hi)
        self._ref_cache: ActiveSetCache | None = None
        self._polish: ActiveSetCache | None = None  # exact KKT polish of budgeted solves (solve_budget)
        # unconstrained minimiser z(x) = Kz x + kz
        self.Kz = -np.linalg.solve(self.P, self.Lx)
        self.kz = -np.linalg.solve(self.P, self.c0)

    def solve(self, x: np.ndarray, ref: np.ndarray | None = None) -> tuple[np.ndarray, str]:
        """Optimal z for state ``x`` (and stacked reference ``ref``, shape (N k,)).

        The exact KKT solution of the active set at the optimum when one checks (primal and dual
        feasibility, :mod:`doa.qp.fastqp`), else the backend's.  Status ``"solved"`` or
        ``"solver_failed:<backend status>"``.
        """
        if ref is None:
            e, z, status = self.find(self.cache, x, x, None)
        else:
            e, z, status = self.find(self.ref_cache(), np.concatenate([x, ref]), x, ref)
        return z, status

    def find(self, cache: ActiveSetCache, p: np.ndarray, x: np.ndarray, ref: np.ndarray | None):
        """``(entry, z, status)`` at parameter ``p`` of ``cache`` (``x``, or ``[x; ref]``).

        ``entry`` is the cached active set of the optimum (None when the backend's solution had to be used).
        """
        e, v = cache.find(p)
        if e is None:
            r = self._backend_solve(x, ref)
            if r.status != SOLVED:
                return None, r.x, r.status
            e, v = cache.learn(p, r.box_sides if self.G is None else r.sides)
            if e is None:
                return None, r.x, SOLVED
        return e, v[: cache.nz], SOLVED

    def _backend_solve(self, x: np.ndarray, ref: np.ndarray | None):
        """Set the linear term for ``x`` (and ``ref``) and solve: a :class:`~doa.qp.result.QPResult`."""
        c = self.Lx @ x + self.c0
        if ref is not None:
            c = c + self.Lw @ ref
        self.solver.update(c=c)
        return self.solver.solve()

    def solve_direct(self, x: np.ndarray, ref: np.ndarray | None = None) -> tuple[np.ndarray, str]:
        """Take the straightforward step: update the backend's linear term and solve (no active-set cache)."""
        r = self._backend_solve(x, ref)
        return r.x, r.status

    def solve_budget(self, x: np.ndarray, ref: np.ndarray | None = None) -> tuple[np.ndarray, str]:
        """Return the backend's iterate after at most ``max_iter`` iterations, finished or not (no cache use).

        Status ``"solved"`` also when the iteration limit stopped the backend (the caller projects the iterate
        onto its admissible set); ``"solver_failed:<status>"`` for any other stop.  When the backend converged
        within the budget its answer is polished to the exact KKT point of its active set (one solve, as an
        exact step does after a backend solve), so a budget large enough gives the exact controller's move.
        """
        r = self._backend_solve(x, ref)
        if r.status != SOLVED and not r.limit:
            return r.x, r.status
        z = r.x
        if r.status == SOLVED and ref is None:
            if self._polish is None:  # a private set store: never looked up before the backend runs
                self._polish = ActiveSetCache(self.P, self.Lx, self.c0, self.G, self.lo, self.hi, max_sets=64)
            e, v = self._polish.learn(x, r.box_sides if self.G is None else r.sides)
            if e is not None:
                z = v[: self._polish.nz].copy()
        return z, SOLVED

    def ref_cache(self) -> ActiveSetCache:
        """Return the active-set cache over the extended parameter ``[x; ref]`` (built on first use)."""
        if self._ref_cache is None:
            self._ref_cache = ActiveSetCache(self.P, np.hstack([self.Lx, self.Lw]), self.c0, self.G,
                                             self.lo, self.hi)
        return self._ref_cache

    def constraint_rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """All constraints as ``lo <= G z <= hi`` (box bounds expanded to identity rows)."""
        G = np.eye(self.P.shape[0]) if self.G is None else self.G
        return G, self.lo, self.hi


class CondensedCost(NamedTuple):
    """``½ z'Pz + (Lx x + c0 + Lw W)'z`` (constant dropped): the condensed cost of eq. 16/19.

    P : (N p, N p); Lx : (N p, n); c0 : (N p,); Lw : (N p, N k), the term of a stacked output reference W
    """

    P: np.ndarray
    Lx: np.ndarray
    c0: np.ndarray
    Lw: np.ndarray


def condensed_cost(plant: Plant, Bin: np.ndarray, Q: np.ndarray, R: np.ndarray, N: int,
                   z_star: np.ndarray | None = None, w: np.ndarray | None = None) -> CondensedCost:
    """Condense the output-regulation cost of eq. 16 for decision ``z_j`` with input matrix ``Bin``.

    Cost ``sum_j y_j'Q y_j + (z_{j-1} - z*)'R(z_{j-1} - z*)``, ``j = 1..N``; ``z_star`` (p,) defaults to 0,
    ``w`` (n,) is a constant additive input of the state equation (e.g. ``B_v v_st`` of a stuck actuator).
    """
    H, S, y_w = prediction(plant.A, Bin, plant.C, N, w)
    z_star = np.zeros(Bin.shape[1]) if z_star is None else z_star
    Qb = np.kron(np.eye(N), Q)
    Rb = np.kron(np.eye(N), R)
    SQ = S.T @ Qb
    P = SQ @ S + Rb
    P = (P + P.T) / 2
    Lx = SQ @ H
    c0 = SQ @ y_w - Rb @ np.tile(z_star, N)
    return CondensedCost(P, Lx, c0, -SQ)


def condense(plant: Plant, Bin: np.ndarray, Q: np.ndarray, R: np.ndarray, N: int,
             z_star: np.ndarray, w: np.ndarray | None, G, lo, hi,
             max_iter: int | None = None) -> CondensedMPC:
    """:func:`condensed_cost` with the constraints ``lo <= G z <= hi`` (box bounds when ``G`` is None).

    ``max_iter`` is the backend's iteration limit (a solver budget, :meth:`CondensedMPC.solve_budget`).
    """
    cost = condensed_cost(plant, Bin, Q, R, N, z_star, w)
    return CondensedMPC(cost.P, cost.Lx, cost.c0, G, lo, hi, Lw=cost.Lw, max_iter=max_iter)
