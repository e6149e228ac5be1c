"""Comparator schemes against independent solutions: scipy's bounded least squares, Härkegård's closed form,
KKT systems, and the invariants of dynamic FCA (eq. 9, 11, 25)."""

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from doa.controllers import make_controller
from doa.controllers.allocators import AllocatorError, DynamicQPAllocator, QPAllocator, make_allocator, wls
from doa.controllers.comparators import dynamic_allocator, rate_weight
from doa.core.errors import DoaError
from doa.plant.model import cable_effectiveness, load_plant
from doa.simulation.runs import SimulationSpec, simulate


@pytest.fixture(scope="module")
def admire():
    return load_plant("admire")


@pytest.fixture(scope="module")
def robot():
    return load_plant("planar_robot")


def _attainable(B, lo, hi, v):
    """Whether v is attainable: min ||Bu - v|| over the box is zero (scipy, independent of piqp)."""
    r = lsq_linear(B, v, bounds=(lo, hi), method="bvls", tol=1e-14)
    return np.linalg.norm(B @ r.x - v) < 1e-9


@pytest.mark.parametrize("plant_name, fault",
                         [("admire", "none"), ("admire", "tighter"), ("mimo2x5", "none")])
def test_qp_matches_scipy_on_random_feasible_and_infeasible_v(plant_name, fault):
    plant = load_plant(plant_name)
    B, lo, hi = plant.B, plant.fault(fault).lo, plant.fault(fault).hi
    m, d = B.shape[1], B.shape[0]
    rng = np.random.default_rng(7)
    gamma = 1e6
    W_u = np.diag(rng.uniform(0.5, 2.0, m))
    alloc = QPAllocator(m, d, W_u=np.diag(W_u), gamma=gamma)
    kinds = set()
    for scale in (0.05, 0.3, 3.0, 10.0):
        for _ in range(15):
            v = rng.normal(size=d) * scale
            u, status = alloc.allocate(B, v, lo, hi)
            assert status == "solved"
            assert np.all(u >= lo) and np.all(u <= hi)
            A = np.vstack([W_u, np.sqrt(gamma) * B])
            b = np.concatenate([np.zeros(m), np.sqrt(gamma) * v])
            ref = lsq_linear(A, b, bounds=(lo, hi), method="bvls", tol=1e-15).x
            np.testing.assert_allclose(u, ref, atol=1e-8)
            feasible = _attainable(B, lo, hi, v)
            kinds.add(feasible)
            if feasible:
                assert np.linalg.norm(B @ u - v) < 1e-5  # only the 1/γ trade-off remains
            else:
                assert np.linalg.norm(B @ u - v) > 1e-6  # least violation: a discrepancy is recorded
    assert kinds == {True, False}, "the test must see both attainable and unattainable v"


def test_qp_with_a_stuck_actuator_keeps_it_fixed(admire):
    fault = admire.fault("stuck")
    lo, hi = fault.lo.copy(), fault.hi.copy()
    lo[1] = hi[1] = np.deg2rad(-5.0)
    v = np.array([0.2, -0.3, 0.05])
    u, status = wls(admire.B, v, lo, hi)
    assert status == "solved" and u[1] == lo[1]
    free = [0, 2, 3]
    A = np.vstack([np.eye(3), 1e3 * admire.B[:, free]])
    b = np.concatenate([np.zeros(3), 1e3 * (v - admire.B[:, 1] * lo[1])])
    ref = lsq_linear(A, b, bounds=(lo[free], hi[free]), method="bvls", tol=1e-15).x
    np.testing.assert_allclose(u[free], ref, atol=1e-8)


def test_sequential_qp_is_exact_and_minimum_norm_when_the_box_is_inactive(admire):
    v = np.array([0.01, -0.02, 0.005])
    u, status = wls(admire.B, v, admire.limits.lo, admire.limits.hi, gamma=np.inf)
    assert status == "solved"
    np.testing.assert_allclose(u, np.linalg.pinv(admire.B) @ v, atol=1e-9)


def _kkt_dynamic(B, v, u0, W1, W2, S):
    """min ||W1(u - S v)||² + ||W2(u - u0)||² s.t. B u = v, by its KKT system (independent of the closed
    form)."""
    m, d = B.shape[1], B.shape[0]
    H = W1.T @ W1 + W2.T @ W2
    K = np.block([[H, B.T], [B, np.zeros((d, d))]])
    rhs = np.concatenate([W1.T @ W1 @ S @ v + W2.T @ W2 @ u0, v])
    return np.linalg.solve(K, rhs)[:m]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_dynamic_qp_unconstrained_equals_the_closed_form(seed):
    rng = np.random.default_rng(seed)
    B = cable_effectiveness(np.array([[0.5, 0.5], [-0.5, 0.5], [-0.5, -0.5], [0.5, -0.5]]),
                            rng.uniform(-0.3, 0.3, 2))
    W1, W2 = np.diag(rng.uniform(0.5, 2, 4)), np.diag(rng.uniform(1, 20, 4))
    alloc = DynamicQPAllocator(4, 2, W_1=np.diag(W1), W_2=np.diag(W2))
    v, u0 = rng.normal(size=2) * 0.1, rng.normal(size=4) * 0.1
    lo, hi = np.full(4, -100.0), np.full(4, 100.0)  # inactive box
    u, status = alloc.allocate(B, v, lo, hi, u0)
    assert status == "solved"
    closed = alloc.closed_form(B, v, u0)  # u = (E S + G) v + F u(t-T)
    np.testing.assert_allclose(closed, _kkt_dynamic(B, v, u0, W1, W2, np.linalg.pinv(B)), atol=1e-12)
    np.testing.assert_allclose(u, closed, atol=1e-8)
    np.testing.assert_allclose(B @ u, v, atol=1e-9)


def test_dynamic_qp_never_exceeds_the_rate_limits(robot):
    steps = 150
    t = np.arange(steps + 20) * robot.Ts
    ref = np.c_[0.1 * np.sin(2 * np.pi * t / 20), 0.1 * (1 - np.cos(2 * np.pi * t / 20))]
    rec = simulate(SimulationSpec(robot, "unconstrained", "eq33", np.zeros(4), steps,
                                  params={"allocator": "dynamic-qp"}, reference=ref))
    assert rec.attrs["final_status"] == "solved"
    fault = robot.fault("eq33")
    ucmd = rec[[f"ucmd_{i}" for i in range(4)]].to_numpy()  # the allocator's own output, before any clipping
    u = rec[[f"u_{i}" for i in range(4)]].to_numpy()
    step = np.abs(np.diff(np.vstack([np.zeros(4), u]), axis=0))
    cmd_step = np.abs(ucmd[1:] - u[:-1])
    assert np.all(cmd_step <= fault.rate * robot.Ts * (1 + 1e-9) + 1e-15)
    assert np.all(step <= fault.rate * robot.Ts * (1 + 1e-9) + 1e-15)
    assert np.all(ucmd >= fault.lo - 1e-15) and np.all(ucmd <= fault.hi + 1e-15)
    v_d = rec[["vd_0", "vd_1"]].to_numpy()
    v = rec[["v_0", "v_1"]].to_numpy()
    assert np.abs(v_d - v).max() > 1e-4, "eq. 33 makes some v_d unattainable: the discrepancy is the point"


def test_dynamic_fca_produces_v_exactly_inside_the_bounds_of_eq9(robot):
    steps = 120
    t = np.arange(steps + 20) * robot.Ts
    ref = np.c_[0.1 * np.sin(2 * np.pi * t / 20), 0.1 * (1 - np.cos(2 * np.pi * t / 20))]
    for fault_name in ("eq32", "eq33"):
        fault = robot.fault(fault_name)
        rec = simulate(SimulationSpec(robot, "dynamic-fca", fault_name, np.zeros(4), steps, reference=ref))
        assert rec.attrs["final_status"] == "solved"
        X = rec[[f"x_{i}" for i in range(4)]].to_numpy()
        ucmd = rec[[f"ucmd_{i}" for i in range(4)]].to_numpy()
        u = rec[[f"u_{i}" for i in range(4)]].to_numpy()
        u_prev = np.vstack([np.zeros(4), u[:-1]])
        lo_eq9 = np.maximum(fault.lo, u_prev - fault.rate * robot.Ts)
        hi_eq9 = np.minimum(fault.hi, u_prev + fault.rate * robot.Ts)
        assert np.all(ucmd >= lo_eq9 - 1e-9) and np.all(ucmd <= hi_eq9 + 1e-9)
        v_d = rec[["vd_0", "vd_1"]].to_numpy()
        produced = np.array([cable_effectiveness(robot.motors, X[k, :2]) @ ucmd[k] for k in range(steps)])
        np.testing.assert_allclose(produced, v_d, atol=1e-9)


def test_dynamic_region_allocates_exactly_and_contains_the_previous_v(robot):
    rng = np.random.default_rng(3)
    fault = robot.fault("eq33")
    W_p = rate_weight(robot, fault)
    np.testing.assert_allclose(W_p, np.diag(1 / fault.rate))
    for _ in range(10):
        x = np.r_[rng.uniform(-0.3, 0.3, 2), rng.normal(size=2) * 0.01]
        u_prev = rng.uniform(fault.lo, fault.hi)
        lo = np.maximum(fault.lo, u_prev - fault.rate * robot.Ts)
        hi = np.minimum(fault.hi, u_prev + fault.rate * robot.Ts)
        alloc = dynamic_allocator(robot, fault, x, u_prev, lo, hi, W_p)
        region = alloc.region()
        B = robot.B_at(x)
        assert region.contains(B @ u_prev)  # v = B u(t-1) gives u = u(t-1): the region is never empty
        V = region.vertices()
        for _ in range(5):
            w = rng.dirichlet(np.ones(len(V)))
            v = w @ V  # a point of the region
            u = alloc.allocate(v)
            np.testing.assert_allclose(B @ u, v, atol=1e-12)
            assert np.all(u >= lo - 1e-12) and np.all(u <= hi + 1e-12)


def test_unconstrained_mpc_is_the_unconstrained_fca_law(admire):
    unc = make_controller("unconstrained", admire, admire.fault("none"))
    fca = make_controller("fca", admire, admire.fault("none"))
    np.testing.assert_allclose(unc.K, fca.qp.Kz[: admire.d], atol=1e-10)
    x = np.deg2rad([0.1, 0.1, 0.2, 0.1, 0.1])  # small: FCA's constraints inactive
    np.testing.assert_allclose(unc.step(x).v_d, fca.step(x).v_d, atol=1e-8)


def test_allocator_errors():
    with pytest.raises(DoaError, match="unknown allocator 'lp'; valid: dynamic-qp, qp"):
        make_allocator("lp", 4, 3)
    with pytest.raises(AllocatorError, match=r"allocator weight W_u: got shape \(3,\), expected"):
        QPAllocator(4, 3, W_u=[1.0, 2.0, 3.0])
    with pytest.raises(AllocatorError, match="allocator gamma: got -1.0, expected a positive number"):
        QPAllocator(4, 3, gamma=-1)
    with pytest.raises(AllocatorError, match=r"allocator bounds: lo\[0\] = 1 > hi\[0\] = 0"):
        wls(np.eye(2), np.zeros(2), np.array([1.0, 0.0]), np.array([0.0, 1.0]))


def test_dynamic_fca_without_rate_limits_is_an_error(admire):
    import dataclasses

    fault = dataclasses.replace(admire.fault("none"), rate=None)
    with pytest.raises(DoaError, match="dynamic-fca needs rate limits"):
        make_controller("dynamic-fca", admire, fault)


@pytest.mark.parametrize("plant_name, fault",
                         [("mimo2x5", "none"), ("mimo2x5", "stuck"), ("admire", "stuck")])
def test_unsaturated_map_is_the_qp_allocator_where_no_bound_is_active(plant_name, fault):
    """The qp allocator is ``u = Mv v + m0`` exactly where that ``u`` is inside the box.

    For W_u = I, u_d = 0 its free part is ``(I/γ + B_f'B_f)⁻¹ B_f'(v - v_fix)``; it equals piqp's allocation
    wherever it is inside the box, and never where it is not.
    """
    plant = load_plant(plant_name)
    f = plant.fault(fault)
    B, (lo, hi) = plant.B, f.pinned()
    d, m = B.shape
    alloc = QPAllocator(m, d)
    Mv, m0, free = alloc.unsaturated_map(B, lo, hi)
    Bf, fix = B[:, free], ~free
    v_fix = B[:, fix] @ lo[fix]
    closed = np.linalg.solve(np.eye(free.sum()) / 1e6 + Bf.T @ Bf, Bf.T)  # an independent formula
    np.testing.assert_allclose(Mv[free], closed, atol=1e-9)  # cond(I + γ B'B) ~ γ: errors ~ 1e-16 γ
    np.testing.assert_allclose(m0[free], -closed @ v_fix, atol=1e-9)
    assert np.array_equal(m0[fix], lo[fix]) and not Mv[fix].any()
    rng = np.random.default_rng(1)
    seen = set()
    for scale in (0.01, 0.1, 1.0, 5.0):
        for _ in range(10):
            v = rng.normal(size=d) * scale
            u_lin = Mv @ v + m0
            u, status = wls(B, v, lo, hi, fast=False)
            inside = bool(np.all(u_lin[free] >= lo[free]) and np.all(u_lin[free] <= hi[free]))
            seen.add(inside)
            assert status == "solved"
            if inside:
                np.testing.assert_allclose(u, u_lin, atol=1e-10)
            else:
                assert np.abs(u - u_lin).max() > 1e-9
    assert seen == {True, False}


@pytest.mark.parametrize("plant_name, fault",
                         [("mimo2x5", "stuck"), ("admire", "none"), ("admire", "tighter")])
def test_fast_path_equals_the_piqp_path(plant_name, fault):
    """The exact fast path (the unconstrained minimiser when it is inside the box) against piqp + polish."""
    plant = load_plant(plant_name)
    lo, hi = plant.fault(fault).pinned()
    d, m = plant.B.shape
    rng = np.random.default_rng(5)
    W_u = rng.uniform(0.5, 2.0, m)
    u_d = np.clip(rng.normal(size=m) * 0.01, lo, hi)
    alloc = QPAllocator(m, d, W_u=W_u, u_d=u_d)
    n_fast = 0
    for scale in (0.005, 0.05, 0.5, 5.0):
        for _ in range(10):
            v = rng.normal(size=d) * scale
            fast, s1 = wls(plant.B, v, lo, hi, u_d, alloc.W_u, alloc.W_v, 1e6, {}, fast=True)
            slow, s2 = wls(plant.B, v, lo, hi, u_d, alloc.W_u, alloc.W_v, 1e6, {}, fast=False)
            assert s1 == s2 == "solved"
            np.testing.assert_allclose(fast, slow, atol=1e-12)
            Mv, m0, _ = alloc.unsaturated_map(plant.B, lo, hi)
            n_fast += bool(np.allclose(fast, Mv @ v + m0, atol=1e-12))
    assert 5 < n_fast < 35  # both branches taken


def test_unconstrained_shares_the_condensed_builder_with_fca():
    """One condensed-MPC builder: the unconstrained MPC's Hessian and linear terms are FCA-MPC's, exactly."""
    from doa.controllers.comparators import _condensed

    plant = load_plant("mimo2x5")
    fca = make_controller("fca", plant, plant.fault("none"))
    P, Lx, Lw = _condensed(plant, fca.N, plant.defaults.Q, plant.defaults.R_v)
    assert np.array_equal(P, fca.qp.P) and np.array_equal(Lx, fca.qp.Lx) and np.array_equal(Lw, fca.qp.Lw)
