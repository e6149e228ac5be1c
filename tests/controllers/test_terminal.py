"""MPC with terminal ingredients: LQ terminal cost, maximal admissible set, feasible set as the domain.

Truths used: the LQ gain from the Riccati difference equation iterated to its fixed point (not scipy's DARE);
membership of the maximal admissible set from simulating the LQ law (not the LPs that built it); the feasible
set's radius from an LP written here from the plant matrices (not the controller's condensed QP).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog

from doa.controllers import estimable_controllers, make_controller
from doa.core.outcomes import INFEASIBLE, SOLVED
from doa.estimator.bisection import search_ray
from doa.loop.closedloop import ClosedLoop
from doa.plant.model import resolve_plant


def riccati_gain(A, B, Qx, R, iters=20000):
    """LQ gain ``u = K x`` from the Riccati difference equation run to its fixed point."""
    P = Qx.copy()
    for _ in range(iters):
        K = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        Pn = Qx + A.T @ P @ (A + B @ K)
        if np.abs(Pn - P).max() <= 1e-13 * np.abs(P).max():
            return K
        P = Pn
    return K


def model_of(ctl):
    """Return ``(A, Bx, Gc, lo_c, hi_c)``: a terminal controller's prediction model and move constraints."""
    plant = ctl.plant
    if ctl.name == "fca-terminal":
        h = ctl.alloc.healthy
        return (plant.A, plant.Bv, ctl.alloc.F[h], ctl.alloc.lo[h] - ctl.alloc.u0[h],
                ctl.alloc.hi[h] - ctl.alloc.u0[h])
    b = ctl.base
    return plant.A, plant.Bv @ ctl.B[:, b.healthy], np.eye(int(b.healthy.sum())), b.lo_h - b.u_star, \
        b.hi_h - b.u_star


def lp_radius(ctl, d):
    """Largest r with r d feasible: moves δ_j in the constraints, x_N = (simulated) in {Hf x <= hf}."""
    A, Bx, Gc, lo, hi = model_of(ctl)
    n, p = Bx.shape
    N = ctl.N
    nz = N * p + 1  # [δ_0 .. δ_{N-1}, r]
    # x_N as an affine map of the variables, built by stepping the model
    X = np.zeros((n, nz))
    X[:, -1] = d
    for j in range(N):
        X = A @ X
        X[:, j * p:(j + 1) * p] += Bx
    rows, rhs = [ctl.Hf @ X], [ctl.hf]
    for j in range(N):
        S = np.zeros((Gc.shape[0], nz))
        S[:, j * p:(j + 1) * p] = Gc
        rows += [S, -S]
        rhs += [hi, -lo]
    res = linprog(np.r_[np.zeros(nz - 1), -1.0], A_ub=np.vstack(rows), b_ub=np.concatenate(rhs),
                  bounds=[(None, None)] * (nz - 1) + [(0, 1e6)], method="highs")
    assert res.status == 0
    return float(res.x[-1])


def directions(plant, k, seed=0):
    """Return ``k`` random unit state directions spanned by the outputs."""
    rng = np.random.default_rng(seed)
    Cp = np.linalg.pinv(plant.C)
    D = (Cp @ rng.normal(size=(plant.k, k))).T
    return D / np.linalg.norm(D, axis=1)[:, None]


def test_registered_and_estimable():
    """Both variants are registered estimable controllers."""
    assert {"fca-terminal", "standard-terminal"} <= set(estimable_controllers())


@pytest.mark.parametrize("controller", ["fca-terminal", "standard-terminal"])
def test_first_move_is_the_lq_gain(controller):
    """The unconstrained first move is the LQ gain (terminal cost = LQ cost-to-go)."""
    plant = resolve_plant("admire")
    ctl = make_controller(controller, plant, plant.fault("stuck"))
    A, Bx, *_ = model_of(ctl)
    p = Bx.shape[1]
    R = plant.defaults.R_v if controller == "fca-terminal" else plant.defaults.R_u[np.ix_(ctl.healthy,
                                                                                          ctl.healthy)]
    K = riccati_gain(A, Bx, plant.C.T @ plant.defaults.Q @ plant.C, R)
    np.testing.assert_allclose(ctl.qp.Kz[:p], K, atol=1e-8 * np.abs(K).max())


def test_terminal_set_is_the_maximal_admissible_set():
    """A state is in the terminal set iff the LQ law from it never leaves the constraints."""
    plant = resolve_plant("admire")
    ctl = make_controller("fca-terminal", plant, plant.fault("none"))
    A, Bx, Gc, lo, hi = model_of(ctl)
    AK = A + Bx @ ctl.K_lq
    rng = np.random.default_rng(1)
    X = rng.normal(size=(400, plant.n)) * 0.15
    inside = np.all(X @ ctl.Hf.T <= ctl.hf + 1e-9, axis=1)
    ok, Y = np.ones(len(X), dtype=bool), X.copy()
    for _ in range(3000):  # the LQ law from each x, checked against the constraints (truth by simulation)
        g = Y @ (Gc @ ctl.K_lq).T
        ok &= np.all((g <= hi + 1e-9) & (g >= lo - 1e-9), axis=1)
        Y = Y @ AK.T
    np.testing.assert_array_equal(inside, ok)
    assert 40 < inside.sum() < 360  # the sample straddles the boundary


@pytest.mark.parametrize("controller", ["fca-terminal", "standard-terminal"])
def test_infeasible_state_is_an_outcome(controller):
    """Outside the feasible set a step is ``infeasible`` (no exception); inside it is solved."""
    plant = resolve_plant("admire")
    loop = ClosedLoop(plant, "none", controller)
    d = directions(plant, 1, seed=3)[0]
    r = lp_radius(loop.ctl, d)
    assert loop.ctl.step(1.5 * r * d).status == INFEASIBLE
    assert loop.ctl.step(0.5 * r * d).status == SOLVED
    out, _ = loop.run(1.5 * r * d)
    assert out == INFEASIBLE or out == "diverged"


def _check_radii(plant_name, fault, controller, k):
    plant = resolve_plant(plant_name)
    loop = ClosedLoop(plant, fault, controller)
    tol = 1e-3
    for d in directions(plant, k):
        res = search_ray(loop, d, tol=tol)
        r = lp_radius(loop.ctl, d)
        assert res.status == "ok"
        lower, upper = res.decided_by.split("/")
        assert lower == "terminal_set" and upper in ("infeasible", "ncr_bound", "ncr_exit"), res.decided_by
        # the LP radius is inside the final bracket, widened by the bisection tolerance
        assert res.r_lo <= r * (1 + 1e-7) and r <= res.r_hi * (1 + 1e-7), (res, r)
        assert res.r_hi - res.r_lo <= tol * res.r_hi


# slow: the fast twin of [mimo2x5-none-fca-terminal-2] is tests/controllers/test_terminal.py::
# test_bisection_finds_the_feasibility_radius_fast[admire-none-fca-terminal-3] (the same check, other plant)
@pytest.mark.parametrize("plant_name, fault, controller, k", [
    ("admire", "none", "fca-terminal", 3), ("admire", "stuck", "standard-terminal", 2),
    pytest.param("mimo2x5", "none", "fca-terminal", 2, marks=pytest.mark.slow),
    ("mimo2x5", "stuck", "standard-terminal", 2)])
def test_bisection_finds_the_feasibility_radius_fast(plant_name, fault, controller, k):
    """The bisection's bracket holds the LP feasibility radius: a few rays on ADMIRE and mimo2x5."""
    _check_radii(plant_name, fault, controller, k)


@pytest.mark.slow
@pytest.mark.parametrize("plant_name", ["admire", "mimo2x5"])
@pytest.mark.parametrize("fault", ["none", "stuck"])
@pytest.mark.parametrize("controller", ["fca-terminal", "standard-terminal"])
def test_bisection_finds_the_feasibility_radius(plant_name, fault, controller):
    """The bracket holds the LP feasibility radius: mimo2x5, ADMIRE; none, stuck; both variants; 16 rays."""
    _check_radii(plant_name, fault, controller, 16)


def test_states_just_inside_the_feasible_set_are_solved():
    """ADMIRE, elevon stuck, fca-terminal: just below the LP radius the moves form a sliver where piqp ran out
    of iterations (a ray once ended solver_failed); every such state is solved and its plan meets the
    constraints (DAQP answers when piqp cannot)."""
    plant = resolve_plant("admire")
    ctl = make_controller("fca-terminal", plant, plant.fault("stuck"))
    d = directions(plant, 16)[15]
    r = lp_radius(ctl, d)
    qp = ctl.qp
    for frac in (1 - 1e-4, 1 - 2e-5, 1 - 1e-6):
        x = frac * r * d
        z, status = qp.solve(x)
        assert status == SOLVED, (frac, status)
        g, t = qp.G @ z, qp.Gt @ z + qp.Tx @ x
        scale = 1 + float(np.abs(qp.ht).max())
        assert np.all(g <= qp.hi + 1e-9 * scale) and np.all(g >= qp.lo - 1e-9 * scale)
        assert np.all(t <= qp.ht + 1e-9 * scale)
    assert qp.solve(1.001 * r * d)[1] == INFEASIBLE
