"""Optimisation-based control allocators of the paper's comparisons (QCAT ``wls``, Härkegård's dynamic QP).

Both map a desired virtual control ``v`` (d,) to actuator commands ``u`` (m,) inside the current box
``lo <= u <= hi``; when ``v`` is not attainable they return a least-violation ``u``, so ``B u != v``: the
discrepancy the paper's Figs. 4(b) and 6(b) show.  Every QP is solved by piqp.

* ``qp`` — QCAT's weighted least squares:  min ||W_u (u - u_d)||² + γ ||W_v (B u - v)||²  (γ = 1e6),
  or with ``gamma=inf`` the sequential form: first the least-violation set
  argmin ||W_v (B u - v)|| over the box, then min ||W_u (u - u_d)|| over that set.
* ``dynamic-qp`` — Härkegård (JGCD 2004, the paper's ref. [23]):
  min ||W_1 (u - S v)||² + ||W_2 (u - u(t-T))||² over the least-violation set, the rate limits folded
  into the box (eq. 9).  Since ||W_1(u - Sv)||² + ||W_2(u - u0)||² = ||W (u - u_d)||² + const with
  W² = W_1'W_1 + W_2'W_2 and u_d = W⁻²(W_1'W_1 S v + W_2'W_2 u0), it is the sequential ``qp`` with
  ``W_u = W`` and that ``u_d``.

Actuators with ``lo == hi`` (stuck) are fixed and eliminated before the QP.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
import scipy.linalg

from doa.core.errors import AllocatorError, unknown_name
from doa.core.outcomes import SOLVED
from doa.qp.backend import make_backend

FIXED_TOL = 1e-12  # an actuator whose box is narrower than this is fixed at its bound


def _weight(W, m: int, name: str) -> np.ndarray:
    """Return a weight given as None (identity), a positive scalar, an (m,) diagonal or an (m, m) matrix."""
    if W is None:
        return np.eye(m)
    W = np.asarray(W, dtype=float)
    given = W.shape
    if W.ndim == 0:
        W = float(W) * np.eye(m)
    elif W.ndim == 1:
        W = np.diag(W)
    if W.shape != (m, m) or not np.all(np.isfinite(W)):
        raise AllocatorError(f"allocator weight {name}: got shape {given}, "
                             f"expected a scalar, ({m},) or ({m}, {m})")
    if np.linalg.matrix_rank(W) < m:
        raise AllocatorError(f"allocator weight {name}: got a singular matrix, expected full rank {m}")
    return W


def _solve(P, c, lo, hi, A=None, b=None, eps=1e-11, cache: dict | None = None, polish: bool = False
           ) -> tuple[np.ndarray, str]:
    """Box (and optionally equality) QP ``min ½u'Pu + c'u`` on the QP backend; ``cache`` keeps set-up ones.

    A cached backend of the same shape is updated (only the data that changed) instead of set up again.
    ``polish`` (box QP with positive definite ``P`` only) refines the interior-point iterate to the exact
    optimum.
    """
    key = (P.shape[0], A is not None)
    entry = None if cache is None else cache.get(key)
    if entry is None:
        s = make_backend("piqp", eps, 200)
        s.setup(P, c, box_lo=lo, box_hi=hi, A=A, b=b)
        if cache is not None:
            cache[key] = (s, P.copy(), None if A is None else A.copy())
    else:
        s, P0, A0 = entry
        newP = not np.array_equal(P, P0)
        newA = A is not None and not np.array_equal(A, A0)
        s.update(P=P if newP else None, c=c, A=A if newA else None, b=b, box_lo=lo, box_hi=hi)
        if newP or newA:
            cache[key] = (s, P.copy() if newP else P0, A.copy() if newA else A0)
    r = s.solve()
    status = r.status
    x = np.clip(r.x, lo, hi)  # interior-point iterate onto the box (moves it by < eps)
    if status != SOLVED:
        return x, status
    return (_polish(P, c, lo, hi, x) if polish else x), SOLVED


def _polish(P, c, lo, hi, x, tol=1e-4, max_iter=20):
    """Exact box-QP optimum by a primal-dual active-set iteration started from piqp's iterate.

    Interior-point iterates of an ill-conditioned ``P`` (γ = 1e6) are accurate to ~1e-6 only.  Starting from
    the bounds piqp's ``x`` is near, each pass solves ``P_ff x_f = -(c_f + P_fa x_a)`` with the active bounds
    fixed, adds violated bounds and frees bounds whose multiplier has the wrong sign; the result is returned
    only when it satisfies the KKT conditions (then it is the exact optimum), else piqp's ``x``.
    """
    width = np.maximum(hi - lo, 1e-300)
    at_lo, at_hi = x <= lo + tol * width, x >= hi - tol * width
    gscale = 1e-12 * (np.abs(P).max() * (1.0 + np.abs(lo).max() + np.abs(hi).max()) + np.abs(c).max())
    for _ in range(max_iter):
        act = at_lo | at_hi
        y = np.where(at_lo, lo, np.where(at_hi, hi, 0.0))
        f = ~act
        if f.any():
            y[f] = np.linalg.solve(P[np.ix_(f, f)], -(c[f] + P[np.ix_(f, act)] @ y[act]))
        g = P @ y + c  # KKT: g = 0 on free entries, >= 0 at a lower bound, <= 0 at an upper bound
        below, above = f & (y < lo), f & (y > hi)
        wrong_lo, wrong_hi = at_lo & (g < -gscale), at_hi & (g > gscale)
        if not (below.any() or above.any() or wrong_lo.any() or wrong_hi.any()):
            return y
        at_lo = (at_lo & ~wrong_lo) | below
        at_hi = (at_hi & ~wrong_hi) | above
    return x


def _reduced(B, v, lo, hi, u_d, W_u, W_v):
    """Reduce the WLS problem to the free actuators (a box narrower than ``FIXED_TOL`` fixes an actuator).

    Returns ``free`` (m,) mask, ``u`` (m,) with the fixed entries set, ``vf`` what the free actuators must
    produce, ``Bf``, ``Hu``, ``cu`` (``||W_u(u - u_d)||² = uf'Hu uf + 2 cu'uf + const``), ``WvB`` and the
    free bounds ``lf``, ``hf``.
    """
    if np.any(lo > hi + FIXED_TOL):
        i = int(np.argmax(lo - hi))
        raise AllocatorError(f"allocator bounds: lo[{i}] = {lo[i]:.6g} > hi[{i}] = {hi[i]:.6g}, "
                             "expected lo <= hi")
    free = hi - lo > FIXED_TOL
    u = np.where(free, 0.0, (lo + hi) / 2)
    vf = v - B[:, ~free] @ u[~free]  # what the free actuators must produce
    Bf = B[:, free]
    Wf = W_u[:, free]
    Hu = Wf.T @ Wf
    cu = Wf.T @ (W_u[:, ~free] @ u[~free] - W_u @ u_d)
    return free, u, vf, Bf, Hu, cu, W_v @ Bf, lo[free], hi[free]


def _defaults(B, u_d, W_u, W_v):
    d, m = B.shape
    u_d = np.zeros(m) if u_d is None else np.asarray(u_d, dtype=float)
    return u_d, np.eye(m) if W_u is None else W_u, np.eye(d) if W_v is None else W_v


def wls(B: np.ndarray, v: np.ndarray, lo: np.ndarray, hi: np.ndarray, u_d: np.ndarray | None = None,
        W_u: np.ndarray | None = None, W_v: np.ndarray | None = None, gamma: float = 1e6,
        cache: dict | None = None, fast: bool = True) -> tuple[np.ndarray, str]:
    """QCAT's weighted-least-squares allocation, exactly (piqp).

    ``min ||W_u (u - u_d)||² + γ ||W_v (B u - v)||²`` s.t. ``lo <= u <= hi``; ``gamma=inf`` solves the
    sequential problem (least violation first, then ``||W_u (u - u_d)||`` over the least-violation set).

    With finite ``gamma`` and ``fast`` (default), the unconstrained minimiser ``-P⁻¹c`` is tried first: when
    it is inside the box it *is* the optimum of the strictly convex QP (the value piqp's iterate, polished
    onto the all-free active set, is computed from), and piqp is not called.

    Parameters
    ----------
    B : (d, m); v : (d,); lo, hi : (m,); u_d : (m,), default 0; W_u : (m, m); W_v : (d, d)
    cache : dict, optional; keeps piqp solvers between calls (an allocator's own)

    Returns
    -------
    u : (m,) inside the box; status : ``"solved"`` or ``"solver_failed:<piqp status>"``
    """
    u_d, W_u, W_v = _defaults(B, u_d, W_u, W_v)
    free, u, vf, Bf, Hu, cu, WvB, lf, hf = _reduced(B, v, lo, hi, u_d, W_u, W_v)
    if not free.any():
        return u, SOLVED
    if math.isinf(gamma):
        # stage 1: the least-violation set {u : B u = v1}, v1 = B u1 (the minimiser of ||W_v(Bu - v)|| is
        # unique in B u because W_v is invertible)
        P1 = WvB.T @ WvB
        u1, st = _solve(P1, -WvB.T @ (W_v @ vf), lf, hf, cache=cache)
        if st != SOLVED:
            return u, st
        v1 = Bf @ u1
        if np.linalg.norm(v1 - vf) <= 1e-9 * (1.0 + np.linalg.norm(vf)):
            v1 = vf  # attainable: produce v exactly
        uf, st = _solve(Hu, cu, lf, hf, A=Bf, b=v1, cache=cache)
        if st != SOLVED:  # degenerate equality on the boundary of the attainable set: keep stage 1
            uf, st = u1, SOLVED
    else:
        if not gamma > 0:
            raise AllocatorError(f"allocator gamma: got {gamma!r}, expected a positive number or inf")
        P = Hu + gamma * WvB.T @ WvB
        c = cu - gamma * WvB.T @ (W_v @ vf)
        uf = np.linalg.solve(P, -c) if fast else None  # no bound active: the optimum itself
        if fast and np.all(uf >= lf) and np.all(uf <= hf):
            st = SOLVED
        else:
            uf, st = _solve(P, c, lf, hf, cache=cache, polish=True)
    u[free] = uf
    return u, st


def unsaturated_map(B: np.ndarray, lo: np.ndarray, hi: np.ndarray, u_d: np.ndarray | None = None,
                    W_u: np.ndarray | None = None, W_v: np.ndarray | None = None, gamma: float = 1e6
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return the affine map ``u = Mv v + m0`` that :func:`wls` (finite ``gamma``) is with no bound active.

    With ``P = Hu + γ (W_v B_f)'(W_v B_f)`` over the free actuators ``f`` (the others fixed at their bound):
    ``u_f = P⁻¹ (γ B_f'W_v'W_v (v - B_fix u_fix) - cu)``; it is the optimum exactly when it is inside the box.
    For ``W_u = I``, ``u_d = 0`` and no fixed actuator, ``Mv = (I/γ + B'B)⁻¹ B'`` and ``m0 = 0``.

    Returns
    -------
    Mv : (m, d), zero rows at fixed actuators; m0 : (m,), the fixed positions there; free : (m,) bool
    """
    if math.isinf(gamma):
        raise AllocatorError("allocator gamma: got inf, expected a finite gamma (the sequential form has no "
                             "single affine unsaturated map)")
    d, m = B.shape
    u_d, W_u, W_v = _defaults(B, u_d, W_u, W_v)
    free, u, vf0, Bf, Hu, cu, WvB, _, _ = _reduced(B, np.zeros(d), lo, hi, u_d, W_u, W_v)
    P = Hu + gamma * WvB.T @ WvB
    Mv = np.zeros((m, d))
    m0 = u.copy()
    if free.any():
        Mv[free] = np.linalg.solve(P, gamma * WvB.T @ W_v)
        m0[free] = np.linalg.solve(P, -(cu - gamma * WvB.T @ (W_v @ vf0)))
    return Mv, m0, free


class QPAllocator:
    """QCAT's WLS allocator (``qp``): ``allocate(B, v, lo, hi, u_prev) -> (u, status)``.

    Parameters
    ----------
    m : number of actuators; d : virtual controls
    W_u : (m,) or (m, m); W_v : (d,) or (d, d); u_d : (m,) desired position (default 0)
    gamma : weight of the virtual-control error (default 1e6, QCAT's); ``inf`` for the sequential form
    """

    dynamic = False  # uses static position limits unless told otherwise

    def __init__(self, m: int, d: int, W_u=None, W_v=None, u_d=None, gamma: float = 1e6, rate=None, Ts=None):
        self.W_u = _weight(W_u, m, "W_u")
        self.W_v = _weight(W_v, d, "W_v")
        self.u_d = np.zeros(m) if u_d is None else np.asarray(u_d, dtype=float)
        if self.u_d.shape != (m,):
            raise AllocatorError(f"allocator u_d: got shape {self.u_d.shape}, expected ({m},)")
        gamma = float(gamma)
        if not gamma > 0:
            raise AllocatorError(f"allocator gamma: got {gamma!r}, expected a positive number or inf")
        self.gamma = gamma
        self.cache: dict = {}

    def allocate(self, B, v, lo, hi, u_prev=None) -> tuple[np.ndarray, str]:
        """Actuator commands (m,) for ``v`` (d,) with effectiveness ``B`` (d, m) inside ``[lo, hi]``."""
        return wls(B, v, lo, hi, self.u_d, self.W_u, self.W_v, self.gamma, self.cache)

    def unsaturated_map(self, B, lo, hi) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return ``(Mv, m0, free)``: :meth:`allocate` is ``u = Mv v + m0`` while no bound is active."""
        return unsaturated_map(B, lo, hi, self.u_d, self.W_u, self.W_v, self.gamma)


class DynamicQPAllocator:
    """Härkegård's dynamic allocator (``dynamic-qp``), least-violation set, rate limits in the box.

    Parameters
    ----------
    m, d : sizes
    W_1 : (m,) or (m, m), weight of ``u - S v`` (default I)
    W_2 : (m,) or (m, m), weight of ``u - u(t-T)`` (default ``diag(rate)⁻¹``, the W_p of eq. 24, or I)
    S : (m, d) steady-state distribution; default ``pinv(B)`` at the current B (recomputed with B(x))
    W_v : (d,) or (d, d) weight of the violation ``B u - v``
    """

    dynamic = True

    def __init__(self, m: int, d: int, W_1=None, W_2=None, S=None, W_v=None, rate=None, Ts=None,
                 gamma=math.inf):
        self.W_1 = _weight(W_1, m, "W_1")
        if W_2 is None and rate is not None:
            W_2 = 1.0 / np.asarray(rate, dtype=float)
        self.W_2 = _weight(W_2, m, "W_2")
        self.W_v = _weight(W_v, d, "W_v")
        self.S = None if S is None else np.asarray(S, dtype=float)
        if self.S is not None and self.S.shape != (m, d):
            raise AllocatorError(f"allocator S: got shape {self.S.shape}, expected ({m}, {d})")
        H1, H2 = self.W_1.T @ self.W_1, self.W_2.T @ self.W_2
        self.H1, self.H2 = H1, H2
        self.W = np.real(scipy.linalg.sqrtm(H1 + H2))  # W = (W_1² + W_2²)^½
        self.Wm2 = np.linalg.inv(H1 + H2)  # W⁻²
        self.gamma = float(gamma)
        self.cache: dict = {}

    def target(self, B, v, u_prev) -> np.ndarray:
        """``u_d = W⁻² (W_1² S v + W_2² u(t-T))``: the unconstrained minimiser without ``B u = v``."""
        S = np.linalg.pinv(B) if self.S is None else self.S
        u_prev = np.zeros(B.shape[1]) if u_prev is None else u_prev
        return self.Wm2 @ (self.H1 @ S @ v + self.H2 @ u_prev)

    def closed_form(self, B, v, u_prev) -> np.ndarray:
        """Unconstrained solution ``u = (E S + G) v + F u(t-T)`` (Härkegård 2004), for tests and checks."""
        Winv = np.linalg.inv(self.W)
        G = Winv @ np.linalg.pinv(B @ Winv)
        IGB = np.eye(B.shape[1]) - G @ B
        E = IGB @ self.Wm2 @ self.H1
        F = IGB @ self.Wm2 @ self.H2
        S = np.linalg.pinv(B) if self.S is None else self.S
        return (E @ S + G) @ v + F @ u_prev

    def allocate(self, B, v, lo, hi, u_prev=None) -> tuple[np.ndarray, str]:
        """Actuator commands (m,) for ``v`` (d,) inside the (rate-folded) box ``[lo, hi]``."""
        return wls(B, v, lo, hi, self.target(B, v, u_prev), self.W, self.W_v, self.gamma, self.cache)


ALLOCATORS: dict[str, Callable] = {"qp": QPAllocator, "dynamic-qp": DynamicQPAllocator}


def make_allocator(name: str, m: int, d: int, **params):
    """Build the allocator registered as ``name`` (an unknown name lists the valid ones)."""
    if name not in ALLOCATORS:
        raise unknown_name("allocator", name, ALLOCATORS)
    try:
        return ALLOCATORS[name](m, d, **params)
    except TypeError as exc:
        raise AllocatorError(f"allocator {name!r}: bad parameters {sorted(params)} ({exc})") from None
