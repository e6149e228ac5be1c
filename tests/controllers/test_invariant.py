"""Terminal ingredients (doa.controllers.invariant) on small loops whose answers are known or simulated.

Truths: the LQ cost and gain from the Riccati difference equation iterated to its fixed point; the maximal
admissible set of a diagonal loop in closed form (the box itself); membership of ``O_inf`` of a coupled loop
by simulating the loop from each state; a facet of the returned polytope is never redundant.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog

from doa.controllers.invariant import lq_terminal, maximal_admissible_set
from doa.core.errors import DoaError


def riccati(A, B, Qx, R, iters=20000):
    """Return ``(P, K)`` of the Riccati difference equation at its fixed point."""
    P = Qx.copy()
    for _ in range(iters):
        K = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        Pn = Qx + A.T @ P @ (A + B @ K)
        if np.abs(Pn - P).max() <= 1e-14 * np.abs(P).max():
            return Pn, K
        P = Pn
    raise AssertionError("the Riccati iteration did not settle")


def test_lq_terminal_is_the_riccati_fixed_point():
    A = np.array([[1.2, 0.1], [0.0, 0.9]])  # one unstable mode
    B = np.array([[0.0], [1.0]])
    Qx, R = np.diag([1.0, 0.5]), np.array([[0.3]])
    P, K = lq_terminal(A, B, Qx, R)
    P_ref, K_ref = riccati(A, B, Qx, R)
    np.testing.assert_allclose(P, P_ref, rtol=1e-10)
    np.testing.assert_allclose(K, K_ref, rtol=1e-10)
    assert np.array_equal(P, P.T) and np.abs(np.linalg.eigvals(A + B @ K)).max() < 1


def test_lq_terminal_refuses_an_unstable_mode_no_input_reaches():
    A, B = np.diag([1.5, 0.5]), np.array([[0.0], [1.0]])  # the unstable mode is not reachable
    with pytest.raises(DoaError, match="no LQ terminal cost"):
        lq_terminal(A, B, np.eye(2), np.eye(1))


def test_a_diagonal_contraction_keeps_its_box():
    """``x+ = 0.5 x`` under ``|x_i| <= 1``: every state of the box stays in it, ``O_inf`` is the box."""
    Hf, hf, t = maximal_admissible_set(0.5 * np.eye(2), np.eye(2), -np.ones(2), np.ones(2))
    assert t == 1  # the step-1 rows are redundant in the step-0 box
    got = sorted((tuple(float(v) + 0.0 for v in np.round(a, 12)), round(float(b), 12)) for a, b in zip(Hf, hf,
                                                                                                      strict=True))
    assert got == sorted([((1.0, 0.0), 1.0), ((0.0, 1.0), 1.0), ((-1.0, 0.0), 1.0), ((0.0, -1.0), 1.0)])


def _stays(AK, H, lo, hi, X, steps=400):
    """Whether the loop ``x+ = AK x`` from each row of ``X`` keeps ``lo <= H x <= hi`` for ``steps`` steps."""
    ok, Y = np.ones(len(X), dtype=bool), X.copy()
    for _ in range(steps):
        g = Y @ H.T
        ok &= np.all((g <= hi + 1e-9) & (g >= lo - 1e-9), axis=1)
        Y = Y @ AK.T
    return ok


def test_membership_equals_simulation_and_no_facet_is_redundant():
    AK = np.array([[0.9, 0.5], [-0.3, 0.7]])  # a rotating stable loop: O_inf is cut by later steps
    H = np.array([[1.0, 0.0], [0.4, 1.0]])
    lo, hi = np.array([-1.0, -0.5]), np.array([1.0, 2.0])
    Hf, hf, t = maximal_admissible_set(AK, H, lo, hi)
    assert t >= 2 and np.allclose(np.linalg.norm(Hf, axis=1), 1.0)
    X = np.random.default_rng(0).uniform(-2.5, 2.5, size=(3000, 2))
    inside = np.all(X @ Hf.T <= hf + 1e-9, axis=1)
    np.testing.assert_array_equal(inside, _stays(AK, H, lo, hi, X))
    assert 300 < inside.sum() < 2700
    for i in range(len(hf)):  # dropping any facet enlarges the set
        others = np.delete(np.arange(len(hf)), i)
        res = linprog(-Hf[i], A_ub=np.vstack([Hf[others], Hf[i]]), b_ub=np.r_[hf[others], hf[i] + 1.0],
                      bounds=(None, None), method="highs")
        assert -res.fun > hf[i] + 1e-6


def test_unstable_loops_and_bounds_at_zero_are_refused():
    with pytest.raises(DoaError, match="not stable"):
        maximal_admissible_set(np.diag([1.0, 0.5]), np.eye(2), -np.ones(2), np.ones(2))
    with pytest.raises(DoaError, match="origin is not inside"):
        maximal_admissible_set(0.5 * np.eye(2), np.eye(2), np.array([-1.0, 0.0]), np.ones(2))
