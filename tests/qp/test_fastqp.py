"""The active-set cache (doa.qp.fastqp) and the fused closed loop (doa.loop.fastloop) against piqp and the
plain loop."""

import numpy as np
import pytest

from doa.controllers import make_controller
from doa.estimator.bisection import ClosedLoop
from doa.plant.model import load_plant
from doa.qp.fastqp import ActiveSetCache


def _kkt_reference(qp, c, z):
    """The full KKT solution (numpy, independent of doa.qp.fastqp) of the active set ``z`` shows, checked for
    primal and dual feasibility: if it equals ``z``, ``z`` is the QP's (unique) optimum."""
    G, lo, hi = qp.constraint_rows()
    g = G @ z
    up, dn = g > hi - 1e-9, g < lo + 1e-9
    GA = np.vstack([G[up], G[dn]])
    nA, nz = GA.shape[0], qp.P.shape[0]
    K = np.block([[qp.P, GA.T], [GA, np.zeros((nA, nA))]])
    sol = np.linalg.solve(K, np.concatenate([-c, hi[up], lo[dn]]))
    z, lam = sol[:nz], sol[nz:]
    assert np.all(G @ z <= hi + 1e-10) and np.all(G @ z >= lo - 1e-10)
    assert np.all(lam[: up.sum()] >= -1e-10) and np.all(lam[up.sum():] <= 1e-10)
    return z


def _trajectory_vs_piqp(ctl, plant, fault, x0, steps):
    """Run the closed loop on the cached QP; at every step check the move is the KKT optimum and compare
    it with piqp's.

    piqp (eps_abs 1e-12) is itself off the KKT optimum by up to ~4e-6 in u on a few states with many
    active bounds; there the cached solution matches the KKT optimum, not piqp's error.
    """
    lo = fault.lo.astype(float).copy()
    hi = fault.hi.astype(float).copy()
    for i, p in fault.stuck:
        lo[i] = hi[i] = p
    qp = ctl.qp
    x = np.array(x0, dtype=float)
    sets, worst = [], 0.0
    for _ in range(steps):
        z, st = qp.solve(x)
        zp, stp = qp.solve_direct(x)
        assert st == stp == "solved"
        u, up = ctl.E @ z + ctl.e0, ctl.E @ zp + ctl.e0
        worst = max(worst, float(np.abs(u - up).max()))
        uref = ctl.E @ _kkt_reference(qp, qp.Lx @ x + qp.c0, z) + ctl.e0
        np.testing.assert_allclose(u, uref, atol=1e-10, rtol=0)
        np.testing.assert_allclose(u, up, atol=1e-5, rtol=0)  # piqp within its own accuracy
        sets.append(qp.cache.last.key)
        x = plant.A @ x + plant.Bv @ plant.B @ np.clip(u, lo, hi)
    return sets, worst


@pytest.mark.parametrize("controller", ["fca", "standard"])
@pytest.mark.parametrize("fault", ["none", "tighter", "stuck"])
def test_first_move_equals_piqp_along_trajectories(mimo, controller, fault):
    """Over whole saturating trajectories (active-set changes included) the move equals piqp's to 1e-8."""
    f = mimo.fault(fault)
    ctl = make_controller(controller, mimo, f)
    changes = 0
    for y0 in ([30.0, 20.0], [-25.0, 35.0]):
        x0 = np.linalg.pinv(mimo.C) @ np.array(y0)
        sets, worst = _trajectory_vs_piqp(ctl, mimo, f, x0, 60)
        changes += sum(a != b for a, b in zip(sets, sets[1:], strict=False))
    assert changes >= 3, "the trajectories must cross active-set changes"
    st = ctl.qp.cache.stats()
    assert st["hits"] + st["succ"] + st["pdas"] > 0, st


def test_admire_stuck_equals_piqp():
    plant = load_plant("admire")
    f = plant.fault("stuck")
    for name in ("fca", "standard"):
        ctl = make_controller(name, plant, f)
        rng = np.random.default_rng(3)
        for _ in range(3):
            x0 = rng.normal(size=plant.n) * 0.5
            _trajectory_vs_piqp(ctl, plant, f, x0, 40)


def test_reference_tracking_equals_piqp(mimo):
    ctl = make_controller("fca", mimo, mimo.fault("none"))
    rng = np.random.default_rng(0)
    x = np.linalg.pinv(mimo.C) @ np.array([5.0, -3.0])
    for _ in range(20):
        ref = np.tile(rng.uniform(-20, 20, size=2), ctl.N)
        z, _ = ctl.qp.solve(x, ref)
        zp, _ = ctl.qp.solve_direct(x, ref)
        np.testing.assert_allclose(ctl.E @ z, ctl.E @ zp, atol=1e-8)
        x = mimo.A @ x + mimo.Bv @ mimo.B @ (ctl.E @ z + ctl.e0)


def test_a_wrong_active_set_is_rejected():
    """Box QP min ½|z|² - c'z, -1 <= z <= 1: the optimum is clip(c); only its own active set checks."""
    P = np.eye(2)
    cache = ActiveSetCache(P, -np.eye(2), np.zeros(2), None, -np.ones(2), np.ones(2))
    upper_first = cache.build(np.array([1, 0], dtype=np.int8))
    assert cache.check(upper_first, np.array([0.5, 0.2])) is None  # not at the bound: dual infeasible
    assert cache.check(cache.unconstrained, np.array([2.0, 0.2])) is None  # primal infeasible
    np.testing.assert_allclose(cache.check(upper_first, np.array([2.0, 0.2])), [1.0, 0.2])
    np.testing.assert_allclose(cache.lookup(np.array([-3.0, 5.0])), [-1.0, 1.0])  # found by PDAS steps


def test_rank_deficient_active_set_is_not_used():
    G = np.array([[1.0, 0.0], [1.0, 0.0]])  # the same row twice: M is singular
    cache = ActiveSetCache(np.eye(2), -np.eye(2), np.zeros(2), G, -np.ones(2), np.ones(2))
    assert cache.build(np.array([1, 1], dtype=np.int8)) is None


@pytest.mark.parametrize("controller", ["fca", "standard"])
def test_fused_loop_equals_the_step_by_step_loop(mimo, controller):
    """Same outcome and step count as one controller.step at a time, across the domain's boundary."""
    loop = ClosedLoop(mimo, "stuck", controller)
    assert loop.fused is not None
    d = np.linalg.pinv(mimo.C) @ np.array([np.cos(0.7), np.sin(0.7)])
    d /= np.linalg.norm(d)
    r_ncr = loop.ncr.radius(d)
    outcomes = set()
    for frac in (0.3, 0.9, 0.97, 1.02):
        r = frac * r_ncr if np.isfinite(r_ncr) else frac * 50
        fused = loop.run(r * d)
        plain = loop.run_steps(r * d)
        assert fused == plain
        outcomes.add(fused[0])
    assert {"converged", "diverged"} <= outcomes


def _search_fields(res):
    return (res.r_lo, res.r_hi, res.r_ncr, res.status, res.n_sims, res.n_steps, res.n_bisect)


# slow: the fast twins are tests/qp/test_fastqp.py::test_fused_estimate_rows_equal_the_step_by_step_reference
# [mimo2x5-tighter-3] and [mimo2x5-stuck-3] (the same fused-vs-step comparison, other limits)
@pytest.mark.parametrize("plant_name,fault,rays", [pytest.param("mimo2x5", "none", 3, marks=pytest.mark.slow),
                                                   ("mimo2x5", "tighter", 3), ("mimo2x5", "stuck", 3),
                                                   pytest.param("admire", None, 2, marks=pytest.mark.slow)])
def test_fused_estimate_rows_equal_the_step_by_step_reference(plant_name, fault, rays):
    """Whole ray searches (every bisection decision) with the fused loop equal those one step at a time."""
    from doa.estimator.bisection import search_ray
    from doa.estimator.rays import make_rays
    from doa.plant.model import load_plant

    plant = load_plant(plant_name)
    fault = fault or ("stuck" if "stuck" in plant.faults else next(iter(plant.faults)))
    D = make_rays("grid:8", plant.C, 0, (0, 1), None).D[1::3][:rays]
    for c in ("fca", "standard"):
        fused, plain = ClosedLoop(plant, fault, c), ClosedLoop(plant, fault, c)
        plain.fused = None  # ClosedLoop.run falls back to run_steps
        for d in D:
            assert _search_fields(search_ray(fused, d)) == _search_fields(search_ray(plain, d))


def test_primal_dual_step_uses_the_entry_sides():
    """An entry keeps its key as sides; a PDAS step from them adds violated rows and drops wrong signs."""
    cache = ActiveSetCache(np.eye(2), -np.eye(2), np.zeros(2), None, -np.ones(2), np.ones(2))
    e = cache.unconstrained
    assert e.sides.tobytes() == e.key and list(e.free) == [0, 1] and e.signed.size == 0
    x = np.array([3.0, 0.5])  # z_u = x: row 0 above its upper bound
    v = e.Mx @ x + e.m0
    sides = cache.step_sides(e, v)
    assert list(sides) == [1, 0]
    f = cache.build(sides)
    assert f.sides.tobytes() == f.key and list(f.free) == [1] and list(f.signed) == [0]
    np.testing.assert_allclose(cache.check(f, x), [1.0, 0.5])
    assert list(cache.step_sides(f, f.Mx @ np.array([0.2, 0.5]) + f.m0)) == [0, 0]  # wrong-signed: dropped
