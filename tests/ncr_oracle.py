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
    """``(W, L)`` with ``W A = L W`` spanning the modes with ``|λ| > 1 + tol`` (ordered Schur form of A')."""
    T, Z, q = schur(A.T, output="real", sort=lambda re, im: np.hypot(re, im) > 1 + tol)
    return Z[:, :q].T, T[:q, :q].T


def n_step_radius(A, Bv, d, V_ub, N: int = 300) -> float:
    """Largest ``t`` with ``t d`` steerable to the anti-stable origin in ``N`` steps with ``v`` in
    ``V = {v : G v <= g}`` (``V_ub = (G, g)``); ``inf`` when no anti-stable mode is excited."""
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
