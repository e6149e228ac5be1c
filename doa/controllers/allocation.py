"""Feasible constrained control allocation (paper eq. 10-15, 21-25).

The pseudo-inverse allocator is an affine map from the desired virtual control to actuator commands,

    u = F_full v_d + u0,       F_full [m, d],  u0 [m],

with, for healthy actuators (eq. 11, 22),  u_sa = (I - F B_sa) u_d + F (v_d - v_st)  and stuck actuators at
their position.  Its feasible region (eq. 15, 23, 25) is the polytope {v : lo <= F v + u0 <= hi} over the
healthy rows; the attainable set is the zonotope {B u : u in the box, stuck entries fixed}.

:meth:`Polytope.support` maximises over the polytope's vertices, enumerated once per polytope
(:func:`enumerate_vertices`), and solves an LP (scipy's HiGHS) only where enumeration is too large or not
certain to be exact; the regions here (d <= 6 virtual controls, two bounds per healthy actuator) are
always enumerated, so a process needs no scipy.optimize for them.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from doa.core.errors import DoaError, FaultError
from doa.plant.actuators import ActuatorCondition

COND_MAX = 1e10  # largest admissible condition number of B_sa W^-1 B_sa' before inverting
# vertex enumeration of a polytope (Polytope.support); beyond these limits, or when unsure, an LP decides
MAX_CANDIDATES = 100_000  # candidate points (bases x choices of bound) enumerated at most
SINGULAR_RCOND = 1e-12  # a basis with s_min / s_max below this is singular (rows parallel to rounding)
WELL_RCOND = 1e-6  # ... every other basis must be at least this well conditioned
FEAS_RTOL = 1e-9  # a candidate is a vertex when no row exceeds its bound by more than this relative amount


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

    @cached_property
    def vertex_set(self) -> np.ndarray | None:
        """Vertices (q, d, repeats possible) when the polytope is bounded and small enough to enumerate.

        ``None`` when :func:`enumerate_vertices` cannot vouch for them (unbounded or empty polytope, more
        than :data:`MAX_CANDIDATES` candidates, an ill-conditioned basis); computed once per polytope.
        """
        return enumerate_vertices(self.G, self.g)

    def support(self, c: np.ndarray) -> float:
        """``max c'v`` over the polytope.

        The largest ``c'v`` over :attr:`vertex_set` (exact up to rounding: a bounded polytope's LP optimum
        is attained at a vertex); scipy's HiGHS LP where the vertex set is ``None``.
        """
        V = self.vertex_set
        if V is not None:
            return float(np.max(V @ np.asarray(c, dtype=float)))
        from scipy.optimize import linprog  # imported here: scipy.optimize costs ~0.5 s at start-up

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


def _slabs(G: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows ``a_i`` with bounds ``lo_i <= a_i v <= hi_i`` (``lo_i = -inf`` for a row without an opposite).

    Row ``j`` is the opposite of row ``i`` when ``G_j = -G_i`` exactly (as :meth:`Allocator.region` writes
    them); each pair becomes one two-sided slab.
    """
    opp = np.all(G[:, None, :] == -G[None, :, :], axis=2)
    used = np.zeros(len(G), dtype=bool)
    rows, lo, hi = [], [], []
    for i in range(len(G)):
        if used[i]:
            continue
        used[i] = True
        j = next((int(j) for j in np.flatnonzero(opp[i] & ~used)), None)
        rows.append(G[i])
        hi.append(g[i])
        lo.append(-np.inf if j is None else -g[j])
        if j is not None:
            used[j] = True
    return np.array(rows).reshape(-1, G.shape[1]), np.array(lo, dtype=float), np.array(hi, dtype=float)


def _bounded(G: np.ndarray, A2: np.ndarray) -> bool:
    """Whether ``{v : G v <= g}`` (any ``g``) is certainly bounded; ``A2``: the rows of two-sided slabs.

    Bounded when the two-sided slabs alone span the space; otherwise when the recession cone
    ``{y : G y <= 0}`` is ``{0}``: with ``G`` of rank ``d`` the cone is pointed, so it is not ``{0}`` only if
    it has an extreme ray, the null direction of ``d - 1`` independent rows, and every such direction (both
    signs) is tested.  A direction within rounding of the cone counts as a ray (then an LP decides).
    """
    p, d = G.shape
    if len(A2) and np.linalg.matrix_rank(A2) == d:
        return True
    if np.linalg.matrix_rank(G) < d or math.comb(p, d - 1) > MAX_CANDIDATES:
        return False
    if d == 1:
        rays = np.ones((1, 1))
    else:
        idx = np.array(list(itertools.combinations(range(p), d - 1)))
        rays = np.linalg.svd(G[idx])[2][:, -1, :]  # a null direction of each (d - 1)-subset (K, d)
    Gy = rays @ G.T
    tol = FEAS_RTOL * np.linalg.norm(G, axis=1)
    return not (np.any(np.all(Gy <= tol, axis=1)) or np.any(np.all(-Gy <= tol, axis=1)))


def enumerate_vertices(G: np.ndarray, g: np.ndarray) -> np.ndarray | None:
    """Vertices (q, d) of ``{v : G v <= g}`` by enumeration, or ``None`` when they cannot be vouched for.

    The rows are paired into slabs (:func:`_slabs`); every ``d`` slabs with a nonsingular matrix (a basis)
    and every choice of one finite bound each give a candidate, the solution of ``a_i v = bound_i``; the
    candidates that violate no row by more than :data:`FEAS_RTOL` (relative to ``|a_i| |v| + |bound_i|``)
    are the vertices.  A vertex of a bounded polytope lies on ``d`` independent active rows, so the maximum
    of ``c'v`` over these points is the LP optimum; the tolerance can only admit points a hair outside (an
    upper bound, never a lower one).

    ``None`` (the caller solves an LP instead) when: the polytope is not certainly bounded (:func:`_bounded`),
    there are more than :data:`MAX_CANDIDATES` candidates, some basis has ``s_min / s_max`` between
    :data:`SINGULAR_RCOND` and :data:`WELL_RCOND` (its vertex is not accurate to the tolerance), no
    candidate is feasible (an empty polytope), or ``G``, ``g`` hold a non-finite entry.
    """
    G, g = np.asarray(G, dtype=float), np.asarray(g, dtype=float)
    d = G.shape[1]
    if not (np.all(np.isfinite(G)) and np.all(np.isfinite(g))):
        return None
    A, lo, hi = _slabs(G, g)
    s = len(A)
    two = np.isfinite(lo)
    if s < d or math.comb(s, d) * 2 ** d > MAX_CANDIDATES or not _bounded(G, A[two]):
        return None
    idx = np.array(list(itertools.combinations(range(s), d)))  # (K, d)
    M = A[idx]  # (K, d, d)
    sv = np.linalg.svd(M, compute_uv=False)
    rc = sv[:, -1] / sv[:, 0]
    if np.any((rc >= SINGULAR_RCOND) & (rc < WELL_RCOND)):
        return None
    keep = rc >= WELL_RCOND
    idx, M = idx[keep], M[keep]
    side = np.array(list(itertools.product((False, True), repeat=d)))  # (2^d, d): True = the upper bound
    rhs = np.where(side[None], hi[idx][:, None, :], lo[idx][:, None, :])  # (K, 2^d, d)
    finite = np.all(np.isfinite(rhs), axis=2)  # the choices of finite bounds only
    V = np.linalg.solve(M[:, None], np.where(finite[..., None], rhs, 0.0)[..., None])[..., 0][finite]
    Z = V @ A.T  # (N, s)
    scale = np.abs(V) @ np.abs(A).T
    ok = np.all((Z <= hi + FEAS_RTOL * (scale + np.abs(hi))) &
                (Z >= lo - FEAS_RTOL * (scale + np.abs(lo))), axis=1)  # lo = -inf: always true
    return V[ok] if ok.any() else None


def actuator_label(i: int, names=None) -> str:
    """``2 (prop_stbd)``: the 1-based number of actuator ``i`` and its plant name, when known."""
    if names is not None and 0 <= i < len(names):
        return f"{i + 1} ({names[i]})"
    return str(i + 1)


def build_allocator(B: np.ndarray, fault: ActuatorCondition, W: np.ndarray | None = None,
                    u_d: np.ndarray | None = None, lo: np.ndarray | None = None,
                    hi: np.ndarray | None = None, check_origin: bool = True,
                    names=None) -> Allocator:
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
                             f"(v = 0 needs actuator {actuator_label(i, names)} at {u0[i]:.4g}, outside "
                             f"[{lo[i]:.4g}, {hi[i]:.4g}])")
    return alloc
