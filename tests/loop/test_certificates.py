"""Soundness of the certificates that end simulations early (docs/theory.md §4, §6)."""

import numpy as np
import pytest

from doa.estimator.bisection import CONVERGED, DIVERGED, ClosedLoop
from doa.loop.certificates import null_controllable_region
from doa.plant.model import load_plant


def test_scalar_ncr_interval_closed_form():
    """x+ = λx + v, v in [-1, 2]: NCR = (-2/(λ-1), 1/(λ-1)); for λ < -1 the two-step formula."""
    ncr = null_controllable_region(np.array([[1.5]]), np.array([[1.0]]), lambda c: tuple(sorted((-c[0],
                                                                                                 2 * c[0]))))
    lo, hi = ncr.lo[0] * np.sign(ncr.W[0, 0]), ncr.hi[0] * np.sign(ncr.W[0, 0])
    assert sorted((lo, hi)) == pytest.approx([-4.0, 2.0])
    neg = null_controllable_region(np.array([[-2.0]]), np.array([[1.0]]), lambda c: tuple(sorted((-c[0],
                                                                                                  c[0]))))
    assert neg.radius(np.array([1.0])) == pytest.approx(1.0)  # (|λ| gmax - gmin)/(λ²-1) = 3/3


def test_ncr_of_scalar_oscillating_mode_is_sharp():
    """λ = -2, v in [-1, 1]: NCR = (-1, 1).  From 0.999 the greedy input returns; from 1.001 |x| grows."""
    ncr = null_controllable_region(np.array([[-2.0]]), np.array([[1.0]]), lambda c: (-abs(c[0]), abs(c[0])))
    assert ncr.radius(np.array([1.0])) == pytest.approx(1.0)
    x = 0.999
    for _ in range(60):
        x = -2 * x - np.clip(-2 * x, -1, 1)
    assert x == 0.0
    x = 1.001
    for _ in range(5):
        x = -2 * x - np.clip(-2 * x, -1, 1)  # the input of largest effect cannot hold it
    assert abs(x) > 1.03
    assert ncr.left(np.array([abs(x)]))


@pytest.mark.parametrize("controller", ["fca", "standard"])
@pytest.mark.parametrize("fault", ["none", "stuck"])
def test_states_inside_terminal_set_converge_without_certificate(controller, fault):
    mimo = load_plant("mimo2x5")
    loop = ClosedLoop(mimo, fault, controller)
    cert = loop.cert
    rng = np.random.default_rng(1)
    L = np.linalg.cholesky(np.linalg.inv(cert.P))
    for _ in range(5):
        w = rng.normal(size=mimo.n)
        x = L @ (w / np.linalg.norm(w)) * np.sqrt(cert.gamma) * rng.uniform(0.5, 1.0)
        assert cert.in_ellipsoid(x)
        for _ in range(600):  # plain MPC steps, no certificate
            mv = loop.ctl.step(x)
            assert mv.status == "solved"
            x = loop.plant_step.next(x, np.clip(mv.u, loop.lo, loop.hi))
        assert np.linalg.norm(x) < 1e-8


@pytest.mark.parametrize("controller", ["fca", "standard"])
def test_states_past_the_ncr_never_converge(controller):
    mimo = load_plant("mimo2x5")
    loop = ClosedLoop(mimo, "stuck", controller)
    d = np.linalg.pinv(mimo.C) @ np.array([0.0, 1.0])
    d /= np.linalg.norm(d)
    r = loop.ncr.radius(d) * 1.001
    x = r * d
    z0 = np.abs(loop.ncr.W @ x)
    for _ in range(300):
        mv = loop.ctl.step(x)
        x = loop.plant_step.next(x, np.clip(mv.u, loop.lo, loop.hi))
    assert np.all(np.abs(loop.ncr.W @ x) > 10 * z0)
    assert loop.run(r * d)[0] == DIVERGED


def test_run_outcomes_are_certified(mimo):
    loop = ClosedLoop(mimo, "none", "fca")
    d = np.linalg.pinv(mimo.C) @ np.array([1.0, 1.0])
    d /= np.linalg.norm(d)
    assert loop.run(0.1 * d)[0] == CONVERGED
    assert loop.run(10 * loop.ncr.radius(d) * d)[0] == DIVERGED
    assert loop.run(0.5 * loop.ncr.radius(d) * d, budget=1)[0] == "undecided"


def test_no_certificate_when_the_origin_is_not_an_equilibrium(mimo):
    """The naive u'Ru standard MPC with a stuck actuator settles at an offset: its domain of the origin is
    empty, and a terminal set of x+ = A_cl x (ignoring the offset) would certify convergence falsely."""
    from doa.core.errors import FaultError

    with pytest.raises(FaultError, match="does not have the origin as an equilibrium"):
        ClosedLoop(mimo, "stuck", "standard", {"target": "zero"})
    loop = ClosedLoop(mimo, "none", "standard", {"target": "zero"})  # no stuck actuator: u* = 0 anyway
    assert np.abs(loop.ctl.a_cl).max() == 0.0


def _rotation(rho, theta):
    return rho * np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])


@pytest.mark.parametrize("rho, theta, lo, hi",
                         [(1.1, 0.7, [-1, -1], [1, 1]), (1.03, 2.5, [-1, -0.3], [0.5, 1.0])])
def test_complex_pair_ncr_against_the_n_step_lp(rho, theta, lo, hi):
    """x+ = ρR(θ)x + v, v in a box (symmetric or not), against the N-step LP (tests/ncr_oracle.py).

    r_ncr is an upper bound of the N-step null-controllable radius (an LP on an ordered Schur basis) and
    within 1e-3 of it, and the divergence test accepts every state of the N-step set.
    """
    from ..ncr_oracle import box, n_step_radius

    A, Bv = _rotation(rho, theta), np.eye(2)
    lo, hi = np.array(lo, float), np.array(hi, float)

    def v_range(c):
        return float(np.minimum(c * lo, c * hi).sum()), float(np.maximum(c * lo, c * hi).sum())

    ncr = null_controllable_region(A, Bv, v_range)
    assert ncr.W.shape[0] == 32 and np.iscomplexobj(ncr.eigenvalues)
    N = int(np.ceil(np.log(1e-9) / -np.log(rho)))  # C_N within 1e-9 of the NCR
    for phi in np.linspace(0, 2 * np.pi, 13)[:-1]:
        d = np.array([np.cos(phi), np.sin(phi)])
        r_lp = n_step_radius(A, Bv, d, box(lo, hi), N=N)
        assert r_lp <= ncr.radius(d) <= r_lp * (1 + 1e-3)
        assert not ncr.left(0.999 * r_lp * d)
        assert ncr.left(1.01 * ncr.radius(d) * d) or ncr.radius(d) < r_lp * 1.0101


def test_n_step_oracle_steers_to_the_origin_by_simulation():
    """The oracle's LP inputs, simulated forward, bring 0.99 r_N d to the origin (independent check)."""
    from scipy.optimize import linprog

    A = _rotation(1.1, 0.7)
    N = 40
    d = np.array([0.6, 0.8])
    from ..ncr_oracle import box, n_step_radius

    r = 0.99 * n_step_radius(A, np.eye(2), d, box([-1, -1], [1, 1]), N=N)
    # x_N = A^N x0 + sum A^(N-1-k) v_k = 0 with |v_k| <= 1: feasible, and simulating it reaches the origin
    blocks = [np.linalg.matrix_power(A, N - 1 - k) for k in range(N)]
    res = linprog(np.zeros(2 * N), A_eq=np.hstack(blocks), b_eq=-np.linalg.matrix_power(A, N) @ (r * d),
                  bounds=[(-1, 1)] * (2 * N), method="highs")
    assert res.status == 0
    x = r * d
    for k in range(N):
        x = A @ x + res.x[2 * k: 2 * k + 2]
    assert np.linalg.norm(x) < 1e-6 * np.linalg.norm(np.linalg.matrix_power(A, N) @ (r * d))


def test_series_tail_bound_is_rigorous_for_a_non_normal_block():
    """A non-normal anti-stable block (||L^-1|| > 1 > ρ(L^-1)).

    The truncated series plus its tail bound is at least the sum to 20000 terms.
    """
    from doa.loop.ncr import PolygonSupport, series_support

    L = np.array([[1.2, 5.0], [0.0, 1.1]])
    support = PolygonSupport(np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, -0.5], [0.3, -1.0]]))
    Y = np.array([[1.0, 0.0, -0.6], [0.0, 1.0, 0.8]])
    h, tail, k = series_support(L, Y, support, tol=1e-3)
    ref, Yk, Linv_T = np.zeros(3), Y.copy(), np.linalg.inv(L).T
    for _ in range(20000):
        Yk = Linv_T @ Yk
        ref += support(-Yk)
    assert np.all(h >= ref) and np.all(h - ref <= 2 * tail + 1e-12) and tail > 0


def test_no_antistable_mode_gives_an_empty_ncr_and_runs():
    """A stable plant: no NCR rows, r_ncr = inf, the fused loop runs (it crashed on an empty reduction)."""
    def box(c):
        return -np.abs(c).sum(), np.abs(c).sum()

    ncr = null_controllable_region(np.diag([0.9, 1.0]), np.eye(2), box)
    assert ncr.empty and ncr.radius(np.array([1.0, 0.0])) == np.inf and not ncr.left(np.array([1e9, 1e9]))


def test_orbit_classification():
    """Cycles and fixed points are recurrent, a quasi-periodic band trendless; decaying or growing orbits
    undecided."""
    from doa.loop.orbits import BOUNDED, BOUNDED_BAND, UNDECIDED, classify_orbit, period

    t = np.arange(300)
    cyc = np.column_stack([np.cos(2 * np.pi * t / 3), np.sin(2 * np.pi * t / 3)]) * 5.0
    cyc = np.round(cyc, 12)  # an exact 3-cycle
    V = (cyc**2).sum(axis=1)
    assert period(cyc) == 3 and classify_orbit(cyc, V, band=False) == BOUNDED
    fixed = np.tile([0.3, -0.2], (50, 1))
    assert period(fixed) == 1
    decay = np.column_stack([0.99**t, 0.5 * 0.99**t]) * 10
    assert classify_orbit(decay, (decay**2).sum(axis=1)) == UNDECIDED  # still converging
    grow = decay[::-1].copy()
    assert classify_orbit(grow, (grow**2).sum(axis=1)) == UNDECIDED
    amp = (2 + 0.1 * np.cos(t * 0.37))[:, None]
    quasi = np.column_stack([np.cos(t * np.sqrt(2)), np.sin(t * np.sqrt(2))]) * amp
    assert period(quasi) == 0 and classify_orbit(quasi, (quasi**2).sum(axis=1)) == BOUNDED_BAND
    # the band test is a heuristic: a mode at 1 - 1e-6 decays by 5e-4 over the window and passes it
    slow = np.column_stack([(1 - 1e-6) ** t, np.zeros_like(t, dtype=float)]) * 3.0
    assert classify_orbit(slow, (slow**2).sum(axis=1)) == BOUNDED_BAND
