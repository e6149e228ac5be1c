"""Feasible constrained control allocation (paper eq. 10-15, 21-25).

The pseudo-inverse allocator is an affine map from the desired virtual control to actuator commands,

    u = F_full v_d + u0,       F_full [m, d],  u0 [m],

with, for healthy actuators (eq. 11, 22),  u_sa = (I - F B_sa) u_d + F (v_d - v_st)  and stuck actuators at
their position.  Its feasible region (eq. 15, 23, 25) is the polytope {v : lo <= F v + u0 <= hi} over the
healthy rows; the attainable set is the zonotope {B u : u in the box, stuck entries fixed}.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from doa.core.errors import DoaError, FaultError
from doa.plant.actuators import ActuatorCondition

COND_MAX = 1e10  # largest admissible condition number of B_sa W^-1 B_sa' before inverting


def pseudo_inverse(B: np.ndarray, W: np.ndarray | None = None) -> np.ndarray:
    """Weighted pseudo-inverse ``F = W^-1 B' (B W^-1 B')^-1`` (eq. 12), shape (m, d).

    Raises :class:`FaultError` when ``B W^-1 B'`` is singular or ill-conditioned (the actuators cannot span
    the virtual-control space).
    """
    d, m = B.shape
    W = np.eye(m) if W is None else W
    Winv_Bt = np.linalg.solve(W, B.T)
    M = B @ Winv_Bt
    rank = np.linalg.matrix_rank(B)
    cond = np.linalg.cond(M)
    if rank < d or not np.isfinite(cond) or cond > COND_MAX:
        raise FaultError(f"healthy actuators cannot span the {d}-D virtual-control space "
                         f"(rank {rank}, condition number of B W^-1 B' {cond:.3g}, limit {COND_MAX:g})")
    return Winv_Bt @ np.linalg.inv(M)


@dataclass(frozen=True, eq=False)
class Polytope:
    """H-polytope ``{v : G v <= g}``.

    Attributes
    ----------
    G : ndarray, shape (p, d)
    g : ndarray, shape (p,)
    """

    G: np.ndarray
    g: np.ndarray

    @property
    def dim(self) -> int:
        """Dimension of the ambient space."""
        return self.G.shape[1]

    def contains(self, v: np.ndarray, tol: float = 1e-9) -> bool:
        """Whether ``v`` (shape (d,)) satisfies every half-space to ``tol``."""
        return bool(np.all(self.G @ v <= self.g + tol))

    def support(self, c: np.ndarray) -> float:
        """``max c'v`` over the polytope (scipy's HiGHS LP)."""
        from scipy.optimize import linprog  # imported here: scipy.optimize costs ~0.15 s at start-up

        res = linprog(-c, A_ub=self.G, b_ub=self.g, bounds=[(None, None)] * self.dim, method="highs")
        if res.status != 0:
            raise DoaError(f"support LP failed: {res.message}")
        return float(-res.fun)

    def chebyshev_center(self) -> tuple[np.ndarray, float]:
        """Centre and radius of the largest inscribed ball (LP)."""
        norms = np.linalg.norm(self.G, axis=1)
        c = np.zeros(self.dim + 1)
        c[-1] = -1.0
        from scipy.optimize import linprog

        res = linprog(c, A_ub=np.hstack([self.G, norms[:, None]]), b_ub=self.g,
                      bounds=[(None, None)] * self.dim + [(0, None)], method="highs")
        if res.status != 0:
            raise DoaError(f"Chebyshev-centre LP failed: {res.message}")
        return res.x[:-1], float(res.x[-1])

    def vertices(self) -> np.ndarray:
        """Vertices, shape (q, d), in counter-clockwise order when d = 2 (HalfspaceIntersection)."""
        from scipy.spatial import ConvexHull, HalfspaceIntersection

        centre, radius = self.chebyshev_center()
        if radius <= 1e-12:
            raise DoaError("polytope has an empty interior")
        hs = HalfspaceIntersection(np.hstack([self.G, -self.g[:, None]]), centre)
        pts = hs.intersections
        hull = ConvexHull(pts)
        return pts[hull.vertices]  # ConvexHull orders 2-D vertices counter-clockwise

    def volume(self) -> float:
        """Area (d = 2) or volume (d = 3)."""
        from scipy.spatial import ConvexHull

        return float(ConvexHull(self.vertices()).volume)


@dataclass(frozen=True, eq=False)
class Allocator:
    """Pseudo-inverse allocator ``u = F v + u0`` for one actuator condition.

    Attributes
    ----------
    B : ndarray, shape (d, m)
        Effectiveness of all actuators.
    F : ndarray, shape (m, d)
        Rows of healthy actuators: the weighted pseudo-inverse of ``B_sa``; stuck rows zero.
    u0 : ndarray, shape (m,)
        Offset: ``(I - F B_sa) u_d - F v_st`` on healthy rows, the stuck positions on stuck rows.
    lo, hi : ndarray, shape (m,)
        Current actuator bounds (stuck entries equal to the stuck position).
    healthy : ndarray of bool, shape (m,)
    v_st : ndarray, shape (d,)
        Virtual control produced by the stuck actuators (eq. 21).
    """

    B: np.ndarray
    F: np.ndarray
    u0: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    healthy: np.ndarray
    v_st: np.ndarray

    def allocate(self, v: np.ndarray) -> np.ndarray:
        """Actuator commands, shape (m,), for a desired virtual control ``v`` (shape (d,))."""
        return self.F @ v + self.u0

    def region(self) -> Polytope:
        """Feasible region ``{v : lo <= F v + u0 <= hi}`` (healthy rows), eq. 15/23/25."""
        h = self.healthy
        Fh = self.F[h]
        return Polytope(np.vstack([Fh, -Fh]),
                        np.concatenate([self.hi[h] - self.u0[h], self.u0[h] - self.lo[h]]))

    def attainable_vertices(self) -> np.ndarray:
        """Vertices, shape (q, d), of the attainable set ``{B_sa u_sa + v_st}`` (d = 2 or 3)."""
        return attainable_vertices(self.B, self.lo, self.hi, self.healthy, self.v_st)

    def volume_ratio(self) -> float:
        """vol(feasible region) / vol(attainable set), QCAT's ``vview`` figure (d = 2 or 3)."""
        from scipy.spatial import ConvexHull

        return self.region().volume() / ConvexHull(self.attainable_vertices()).volume


def attainable_vertices(B, lo, hi, healthy, v_st) -> np.ndarray:
    """Vertices of the zonotope ``{B_sa u + v_st : lo_sa <= u <= hi_sa}`` from its box corners."""
    from scipy.spatial import ConvexHull

    idx = np.flatnonzero(healthy)
    corners = np.array(list(itertools.product(*[(lo[i], hi[i]) for i in idx])))
    pts = corners @ B[:, idx].T + v_st
    return pts[ConvexHull(pts).vertices]


def build_allocator(B: np.ndarray, fault: ActuatorCondition, W: np.ndarray | None = None,
                    u_d: np.ndarray | None = None, lo: np.ndarray | None = None,
                    hi: np.ndarray | None = None, check_origin: bool = True) -> Allocator:
    """Pseudo-inverse allocator for ``fault`` (eq. 11, 21-23), repeated over every stuck actuator.

    Parameters
    ----------
    B : ndarray, shape (d, m)
        Nominal effectiveness; the allocator uses ``fault.B_eff(B)``.
    fault : ActuatorCondition
        Limits, stuck actuators and effectiveness gains the allocator is designed for.
    W : ndarray, shape (m, m), optional
        Allocation weight ``W_p`` (identity by default); only its healthy block is used.
    u_d : ndarray, shape (m,), optional
        Desired actuator position (eq. 10); zero for static allocation, ``u(t-1)`` for dynamic FCA.
    lo, hi : ndarray, shape (m,), optional
        Current bounds overriding the fault's (e.g. eq. 9 with rate limits).
    check_origin : bool
        Raise :class:`FaultError` when ``v = 0`` is outside the feasible region (the origin is then not
        an admissible equilibrium).
    """
    v_st = fault.v_st(B)  # what the actuators add beyond the healthy commands (eq. 21), from the condition
    B = fault.B_eff(B)
    d, m = B.shape
    W = np.eye(m) if W is None else W
    if lo is None and hi is None:
        lo, hi = fault.pinned()
    else:
        lo = fault.lo.copy() if lo is None else np.asarray(lo, dtype=float).copy()
        hi = fault.hi.copy() if hi is None else np.asarray(hi, dtype=float).copy()
        for i, p in fault.stuck:
            lo[i] = hi[i] = p
    healthy = fault.healthy
    u_st = fault.u_stuck
    Bsa = B[:, healthy]
    Fsa = pseudo_inverse(Bsa, W[np.ix_(healthy, healthy)])
    F = np.zeros((m, d))
    F[healthy] = Fsa
    u0 = u_st.copy()
    u0[healthy] = -Fsa @ v_st
    if u_d is not None:
        u0[healthy] += (np.eye(Fsa.shape[0]) - Fsa @ Bsa) @ np.asarray(u_d, dtype=float)[healthy]
    alloc = Allocator(B, F, u0, lo, hi, healthy, v_st)
    if check_origin:
        h = healthy
        viol = np.maximum(lo[h] - u0[h], u0[h] - hi[h])
        if np.any(viol > 0):
            i = int(np.flatnonzero(h)[np.argmax(viol)])
            raise FaultError(f"fault {fault.name!r}: the origin is not admissible for the allocator "
                             f"(v = 0 needs actuator {i + 1} at {u0[i]:.4g}, outside "
                             f"[{lo[i]:.4g}, {hi[i]:.4g}])")
    return alloc
