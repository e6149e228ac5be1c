"""The terminal QP's parts (doa.controllers.terminal) against a model stepped by hand.

Truths: the stacked predictions from stepping ``x+ = A x + B δ`` one move at a time; the QP's optimum at a
state against the cost and constraints written from those steps; the feasibility radius against a bisection
on the phase-one violation (a state is feasible when its constraints can be met).
"""

from __future__ import annotations

import numpy as np
import pytest

from doa.controllers import make_controller
from doa.controllers.terminal import FCATerminalMPC, TerminalQP, feasibility_radius, predictions
from doa.core.outcomes import INFEASIBLE, SOLVED
from doa.plant.model import load_plant


def test_predictions_are_the_model_stepped_by_hand():
    rng = np.random.default_rng(0)
    A, B = rng.normal(size=(3, 3)) * 0.6, rng.normal(size=(3, 2))
    N = 5
    Phi, Gam = predictions(A, B, N)
    assert Phi.shape == (15, 3) and Gam.shape == (15, 10)
    for _ in range(5):
        x0, moves = rng.normal(size=3), rng.normal(size=(N, 2))
        x, states = x0, []
        for j in range(N):
            x = A @ x + B @ moves[j]
            states.append(x)
        np.testing.assert_allclose(Phi @ x0 + Gam @ moves.ravel(), np.concatenate(states), rtol=1e-12,
                                   atol=1e-12)


@pytest.fixture(scope="module")
def ctl():
    plant = load_plant("thrusters3")
    c = make_controller("fca-terminal", plant, plant.fault("stuck"), N=4)
    assert isinstance(c, FCATerminalMPC) and isinstance(c.qp, TerminalQP)
    return c


def test_the_solution_is_feasible_and_no_feasible_move_does_better(ctl):
    qp = ctl.qp
    rng = np.random.default_rng(1)
    d = rng.normal(size=4)
    d /= np.linalg.norm(d)
    x = 0.5 * feasibility_radius(ctl, d) * d
    z, status = qp.solve(x)
    assert status == SOLVED and qp.violation(x) <= 1e-9

    def cost(v):
        return 0.5 * v @ qp.H @ v + (qp.Lx @ x) @ v

    def feasible(v):
        g = qp.G @ v
        return np.all(g >= qp.lo - 1e-9) and np.all(g <= qp.hi + 1e-9) and \
            np.all(qp.Gt @ v <= qp.ht - qp.Tx @ x + 1e-9)

    assert feasible(z)
    for _ in range(300):  # feasible points on the segment from z to random moves never cost less
        w = z + rng.normal(size=z.size) * rng.uniform(1e-3, 0.5)
        for s in (1.0, 0.1, 0.01):
            v = z + s * (w - z)
            if feasible(v):
                assert cost(v) >= cost(z) - 1e-9 * (1 + abs(cost(z)))


def test_feasibility_radius_equals_a_bisection_on_the_violation(ctl):
    rng = np.random.default_rng(2)
    for _ in range(3):
        d = rng.normal(size=4)
        d /= np.linalg.norm(d)
        r = feasibility_radius(ctl, d)
        lo, hi = 0.0, 2.0 * r
        for _ in range(50):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if ctl.qp.violation(mid * d) <= 1e-12 else (lo, mid)
        assert np.isclose(r, lo, rtol=1e-6)
        assert ctl.step(1.01 * r * d).status == INFEASIBLE
        assert ctl.step(0.99 * r * d).status == SOLVED
