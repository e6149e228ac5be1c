"""An independent null-controllable-region oracle: the N-step null-controllable radius by one LP.

The anti-stable invariant subspace comes from an ordered real Schur form (not from eigenvectors), and the
N-step set ``C_N = {-sum_{k<N} L^-(k+1) M v_k : v_k in V}`` is an inner approximation of the NCR that
converges to it; its radius along ``d`` is an LP over ``(t, v_0..v_{N-1})``.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import schur
from scipy.optimize import linprog


def antistable_schur(A: np.ndarray, tol: float = 1e-9):
    """Return ``(W, L)``, ``W A = L W``, spanning the modes with ``|λ| > 1 + tol`` (Schur form of A')."""
    T, Z, q = schur(A.T, output="real", sort=lambda re, im: np.hypot(re, im) > 1 + tol)
    return Z[:, :q].T, T[:q, :q].T


def n_step_radius(A, Bv, d, V_ub, N: int = 300) -> float:
    """Largest ``t`` with ``t d`` steerable to the anti-stable origin in ``N`` steps.

    ``v`` lies in
    ``V = {v : G v <= g}`` (``V_ub = (G, g)``) or, with ``V_ub = (E, e, lo, hi)``, in the image
    ``{E u + e : lo <= u <= hi}``; ``inf`` when no anti-stable mode is excited.
    """
    if len(V_ub) == 4:  # v = E u + e: steer with u in the box, the constant e folded into the equality
        E, e, lo, hi = V_ub
        return _n_step_radius_image(A, Bv, d, E, e, lo, hi, N)
    W, L = antistable_schur(A)
    q = W.shape[0]
    if q == 0 or np.linalg.norm(W @ d) < 1e-12:
        return np.inf
    G, g = V_ub
    nv = Bv.shape[1]
    Linv = np.linalg.inv(L)
    M = W @ Bv
    blocks, P = [], Linv.copy()
    for _ in range(N):
        blocks.append(P @ M)
        P = P @ Linv
    A_eq = np.hstack([(W @ d)[:, None], np.hstack(blocks)])  # t W d + sum L^-(k+1) M v_k = 0
    A_ub = np.hstack([np.zeros((N * G.shape[0], 1)), np.kron(np.eye(N), G)])
    c = np.zeros(1 + N * nv)
    c[0] = -1.0
    res = linprog(c, A_ub=A_ub, b_ub=np.tile(g, N), A_eq=A_eq, b_eq=np.zeros(q),
                  bounds=[(0, None)] + [(None, None)] * (N * nv), method="highs")
    assert res.status in (0, 3), res.message
    return np.inf if res.status == 3 else float(res.x[0])


def box(lo, hi):
    """``(G, g)`` of the box ``lo <= v <= hi``."""
    n = len(lo)
    return np.vstack([np.eye(n), -np.eye(n)]), np.concatenate([hi, -np.asarray(lo)])


def _n_step_radius_image(A, Bv, d, E, e, lo, hi, N):
    W, L = antistable_schur(A)
    q = W.shape[0]
    if q == 0 or np.linalg.norm(W @ d) < 1e-12:
        return np.inf
    Linv = np.linalg.inv(L)
    M = W @ Bv
    blocks, const, P = [], np.zeros(q), Linv.copy()
    for _ in range(N):
        blocks.append(P @ M @ E)
        const += P @ M @ e
        P = P @ Linv
    m = E.shape[1]
    A_eq = np.hstack([(W @ d)[:, None], np.hstack(blocks)])
    c = np.zeros(1 + N * m)
    c[0] = -1.0
    res = linprog(c, A_eq=A_eq, b_eq=-const,
                  bounds=[(0, None)] + list(zip(np.tile(lo, N), np.tile(hi, N), strict=True)), method="highs")
    assert res.status in (0, 3), res.message
    return np.inf if res.status == 3 else float(res.x[0])


def controller_set(ctl):
    """Return the admissible virtual controls of an estimable controller in the oracle's form."""
    if hasattr(ctl, "healthy") and hasattr(ctl, "lo_h"):  # standard MPC: the attainable zonotope
        return ctl.B[:, ctl.healthy], ctl.v_st, ctl.lo_h, ctl.hi_h
    return ctl.region.G, ctl.region.g  # FCA-MPC: the feasible region
