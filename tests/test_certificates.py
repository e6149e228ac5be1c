"""Soundness of the certificates that end simulations early (docs/theory.md §4, §6)."""

import numpy as np
import pytest

from doa.bisection import CONVERGED, DIVERGED, ClosedLoop
from doa.certificates import null_controllable_region
from doa.plant import load_plant


def test_scalar_ncr_interval_closed_form():
    """x+ = λx + v, v in [-1, 2]: NCR = (-2/(λ-1), 1/(λ-1)); for λ < -1 the two-step formula."""
    ncr = null_controllable_region(np.array([[1.5]]), np.array([[1.0]]), lambda c: tuple(sorted((-c[0], 2 * c[0]))))
    lo, hi = ncr.lo[0] * np.sign(ncr.W[0, 0]), ncr.hi[0] * np.sign(ncr.W[0, 0])
    assert sorted((lo, hi)) == pytest.approx([-4.0, 2.0])
    neg = null_controllable_region(np.array([[-2.0]]), np.array([[1.0]]), lambda c: tuple(sorted((-c[0], c[0]))))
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
            x = mimo.A @ x + loop.ABv @ np.clip(mv.u, loop.lo, loop.hi)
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
        x = mimo.A @ x + loop.ABv @ np.clip(mv.u, loop.lo, loop.hi)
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
    from doa.errors import FaultError

    with pytest.raises(FaultError, match="does not have the origin as an equilibrium"):
        ClosedLoop(mimo, "stuck", "standard", {"target": "zero"})
    loop = ClosedLoop(mimo, "none", "standard", {"target": "zero"})  # no stuck actuator: u* = 0 anyway
    assert np.abs(loop.ctl.a_cl).max() == 0.0
