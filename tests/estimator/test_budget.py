"""Real-time solver budgets (max_iter): exact at a large budget, admissible at any, simulated verdicts."""

import numpy as np
import pytest
from scipy.optimize import minimize

from doa.controllers import make_controller
from doa.controllers.mpc import project_polytope
from doa.core.errors import DoaError
from doa.core.outcomes import OK_SIMULATED
from doa.estimator.bisection import search_ray
from doa.estimator.rays import make_rays
from doa.loop.closedloop import ClosedLoop, _fusable
from doa.plant.model import load_plant

PLANTS = {"mimo2x5": load_plant("mimo2x5"), "admire": load_plant("admire")}


def _states(plant, rng, k=60):
    return [rng.normal(size=plant.n) * rng.choice([1e-2, 1.0, 30.0, 300.0]) for _ in range(k)]


@pytest.mark.parametrize("plant", PLANTS)
@pytest.mark.parametrize("controller", ["fca", "standard"])
def test_large_budget_equals_the_exact_move(plant, controller):
    """500 piqp iterations (converged, polished): the exact controller's move to 1e-9, every fault."""
    p = PLANTS[plant]
    rng = np.random.default_rng(0)
    for fault in p.faults:
        exact = make_controller(controller, p, p.fault(fault))
        budget = make_controller(controller, p, p.fault(fault), max_iter=500)
        for x in _states(p, rng):
            a, b = exact.step(x), budget.step(x)
            assert b.status == "solved"
            assert np.abs(a.u - b.u).max() <= 1e-9


@pytest.mark.parametrize("controller", ["fca", "standard"])
@pytest.mark.parametrize("it", [1, 2, 4])
def test_small_budget_moves_are_admissible(controller, it):
    """An unfinished iterate is projected: the command is inside the actuator box.

    fca: v_d inside the feasible region, so the pseudo-inverse allocation is); the budget really changes
    the move.
    """
    p = PLANTS["mimo2x5"]
    rng = np.random.default_rng(1)
    for fault in p.faults:
        f = p.fault(fault)
        lo, hi = f.pinned()
        exact = make_controller(controller, p, f)
        ctl = make_controller(controller, p, f, max_iter=it)
        worst = 0.0
        for x in _states(p, rng):
            mv = ctl.step(x)
            assert mv.status == "solved"
            assert np.all(mv.u >= lo - 1e-9) and np.all(mv.u <= hi + 1e-9)
            worst = max(worst, np.abs(mv.u - exact.step(x).u).max())
        assert worst > 1e-3


def test_projection_is_the_euclidean_projection():
    """Against scipy's SLSQP on random polytopes, from a poor guess and from the point itself."""
    rng = np.random.default_rng(2)
    for _ in range(100):
        d, q = int(rng.integers(2, 4)), int(rng.integers(3, 9))
        G, h = rng.normal(size=(q, d)), rng.uniform(0.5, 2, size=q)
        v = rng.normal(size=d) * 3
        ref = minimize(lambda w, v=v: np.sum((w - v) ** 2), np.zeros(d), method="SLSQP",
                       constraints=[{"type": "ineq", "fun": lambda w, G=G, h=h: h - G @ w,
                                     "jac": lambda w, G=G: -G}], options={"ftol": 1e-14, "maxiter": 500})
        for guess in (v, ref.x + 1e-4 * rng.normal(size=d)):
            w = project_polytope(v, G, h, guess)
            assert np.all(G @ w - h <= 1e-9)
            assert np.sum((w - v) ** 2) <= ref.fun + 1e-9
            assert np.abs(w - ref.x).max() <= 1e-5
    G, h = np.eye(2), np.ones(2)
    assert np.array_equal(project_polytope(np.array([0.3, -0.2]), G, h, np.zeros(2)), [0.3, -0.2])


# slow: the fast twin is tests/estimator/test_budget.py::test_budgeted_loop_is_simulation_only[fca]
@pytest.mark.parametrize("controller", ["fca", pytest.param("standard", marks=pytest.mark.slow)])
def test_budgeted_loop_is_simulation_only(controller):
    """Not fused (no active-set cache), status ok_simulated; a large budget brackets the exact domain."""
    p = PLANTS["mimo2x5"]
    loop = ClosedLoop(p, "stuck", controller, {"max_iter": 500})
    exact = ClosedLoop(p, "stuck", controller)
    assert loop.fused is None and not loop.certified and not _fusable(loop.ctl)
    for d in make_rays("grid:4", p.C, 0, (0, 1), None).D[:2]:
        a, b = search_ray(loop, d), search_ray(exact, d)
        assert a.status == OK_SIMULATED and b.status == "ok"
        assert abs(a.r_lo - b.r_lo) <= 2e-3 * b.r_hi


@pytest.mark.parametrize("bad", [0, -3, 2.5, True, "10"])
def test_bad_budget_is_a_one_line_error(bad):
    """Zero, negative, fractional, boolean or text budgets name the field."""
    with pytest.raises(DoaError, match="max_iter: got"):
        make_controller("fca", PLANTS["mimo2x5"], PLANTS["mimo2x5"].fault("none"), max_iter=bad)
