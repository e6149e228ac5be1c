"""Unconstrained MPC + the ``qp`` allocator as an estimable controller, checked against simulation.

Its certificates are the attainable set (divergence) and, near the origin, the affine law
``x+ = (A + B_v B_eff M K) x + B_v B_eff m0`` while the WLS allocator is unsaturated (convergence).  The
reference simulation here is the plain one: ``v = K x``, the allocator's QP solved by piqp every step
(``wls(fast=False)``), the command clipped, ``x+ = A x + B_v B_eff u``.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from doa.cli.app import app
from doa.controllers.allocators import wls
from doa.controllers.protocols import near_origin_law
from doa.estimator.bisection import CONVERGED, DIVERGED, ClosedLoop


def plain_run(loop: ClosedLoop, x0: np.ndarray, steps: int, x_eq: np.ndarray):
    """Simulate with piqp every step; return ``(final state, steps run, every step unsaturated)``."""
    plant, ctl = loop.plant, loop.ctl
    B = ctl.fault.B_eff(plant.B)
    lo, hi = ctl.fault.pinned()
    MK, m0 = ctl.u_map
    x = np.array(x0, dtype=float)
    unsaturated = True
    for t in range(steps):
        if np.abs(x - x_eq).max() < 1e-10 or np.abs(loop.ncr.W @ x).max() > 1e6:
            return x, t, unsaturated
        u, status = wls(B, ctl.K @ x, lo, hi, fast=False)
        assert status == "solved"
        unsaturated &= bool(np.allclose(u, MK @ x + m0, atol=1e-8))
        x = plant.A @ x + plant.Bv @ (B @ np.clip(u, lo, hi))
    return x, steps, unsaturated


# the stuck case runs in the slow set: [none] checks the same agreement; stuck's loop is checked by
# test_a_certified_state_converges_without_saturating[stuck]
@pytest.mark.parametrize("fault", ["none", pytest.param("stuck", marks=pytest.mark.slow)])
def test_run_outcomes_agree_with_long_simulation(mimo, fault):
    """Converged and diverged runs from random states agree with long plain simulations."""
    loop = ClosedLoop(mimo, fault, "unconstrained")
    x_eq = near_origin_law(loop.ctl).x_eq
    rng = np.random.default_rng(7)
    seen = {CONVERGED: 0, DIVERGED: 0}
    for _ in range(14):
        d = rng.normal(size=mimo.n)
        d /= np.linalg.norm(d)
        r = rng.uniform(0.3, 1.3) * loop.ncr.radius(d)
        out, _ = loop.run_steps(r * d)
        x, _, _ = plain_run(loop, r * d, 4000, x_eq)
        if out == CONVERGED:  # really goes to the loop's equilibrium
            assert np.abs(x - x_eq).max() < 1e-9, (r, x)
        elif out == DIVERGED:  # really leaves: the anti-stable modal coordinate blows up
            assert np.abs(loop.ncr.W @ x).max() > 1e6
        seen[out] = seen.get(out, 0) + 1
    assert seen[CONVERGED] >= 3 and seen[DIVERGED] >= 3, seen  # both outcomes were checked


# the fault-free case runs in the slow set: [stuck] checks the same claim; the fault-free loop is checked by
# test_run_outcomes_agree_with_long_simulation[none]
@pytest.mark.parametrize("fault", [pytest.param("none", marks=pytest.mark.slow), "stuck"])
def test_a_certified_state_converges_without_saturating(mimo, fault):
    """A certified state converges to the equilibrium without the allocator ever saturating.

    This is the terminal certificate's claim: from a certified state the loop never leaves the region where
    the allocator is unsaturated, and converges to the equilibrium of its affine law.
    """
    loop = ClosedLoop(mimo, fault, "unconstrained")
    law = near_origin_law(loop.ctl)
    rng = np.random.default_rng(3)
    n_cert = 0
    for _ in range(200):
        x0 = rng.normal(size=mimo.n) * rng.uniform(1, 60)
        if not (loop.cert.in_free(x0) and loop.cert.certifies(x0)[0]):
            continue
        n_cert += 1
        x, _, unsaturated = plain_run(loop, x0, 4000, law.x_eq)
        assert unsaturated and np.abs(x - law.x_eq).max() < 1e-9
        if n_cert == 8:
            break
    assert n_cert == 8


def test_the_affine_law_is_the_closed_loop_in_the_free_region(mimo):
    """Inside the free region one step is ``A_cl x + a_cl``; outside it the allocator saturates."""
    ctl = ClosedLoop(mimo, "stuck", "unconstrained").ctl
    Gx, lo, hi = ctl.free_region()
    B = ctl.fault.B_eff(mimo.B)
    plo, phi = ctl.fault.pinned()
    rng = np.random.default_rng(0)
    inside = outside = 0
    for _ in range(300):
        x = rng.normal(size=mimo.n) * rng.uniform(0.1, 30)
        u, _ = wls(B, ctl.K @ x, plo, phi, fast=False)
        x_next = mimo.A @ x + mimo.Bv @ (B @ u)
        g = Gx @ x
        if np.all(g > lo + 1e-9) and np.all(g < hi - 1e-9):
            inside += 1
            np.testing.assert_allclose(x_next, ctl.A_cl @ x + ctl.a_cl, atol=1e-9)
        elif np.any(g < lo - 1e-6) or np.any(g > hi + 1e-6):
            outside += 1  # some actuator saturates: piqp's u has a bound active
            assert np.any(np.isclose(u, plo) | np.isclose(u, phi))
    assert inside > 20 and outside > 20


def test_equilibrium_and_offset_margin(mimo):
    """With a stuck actuator the loop settles at x_eq, and the free region is shrunk for it.

    γ = 1e6 leaves a residual ``(I - B_f M_f) v_st``; the free region is shrunk by a bound on
    ``|g'(I - A_cl^j) x_eq|`` over every j.
    """
    loop = ClosedLoop(mimo, "stuck", "unconstrained")
    ctl, law = loop.ctl, near_origin_law(loop.ctl)
    assert 0 < np.abs(law.x_eq).max() < 1e-6
    # from the origin itself; 1000 steps (measured: within 1e-16 of x_eq from 600 on, 8e-14 at 300)
    x, _, _ = plain_run(loop, np.zeros(mimo.n), 1000, np.full(mimo.n, np.inf))
    np.testing.assert_allclose(x, law.x_eq, atol=1e-12)
    Gx, lo, hi = ctl.free_region()
    worst = np.zeros(len(lo))
    Aj = np.eye(mimo.n)
    for _ in range(3000):
        worst = np.maximum(worst, np.abs(Gx @ (law.x_eq - Aj @ law.x_eq)))
        Aj = ctl.A_cl @ Aj
    assert np.all(law.lo - lo >= worst) and np.all(hi - law.hi >= worst)
    assert np.all(law.lo - lo < 1e-5)  # and only that much
    healthy = ClosedLoop(mimo, "none", "unconstrained").ctl  # no stuck actuator: u = M K x, no offset
    assert not healthy.a_cl.any() and not near_origin_law(healthy).x_eq.any()
    assert np.array_equal(near_origin_law(healthy).lo, healthy.free_region()[1])


@pytest.mark.slow  # fast: the run outcomes above on the same loop; the CLI path: test_estimate's smoke job
def test_cli_estimate_of_unconstrained_on_eight_rays(tmp_path, mimo):
    """``doa estimate --controller unconstrained --rays grid:8``: r_lo <= r_ncr, checked by simulation."""
    out = tmp_path / "unc.parquet"
    res = CliRunner().invoke(app, ["estimate", "--plant", "mimo2x5", "--fault", "stuck", "--controller",
                                   "unconstrained", "--rays", "grid:8", "--jobs", "1", "--out", str(out),
                                   "--no-figure", "--quiet"])
    assert res.exit_code == 0, res.output
    df = pd.read_parquet(out)
    assert len(df) == 8 and (df.status == "ok").all()
    assert (df.r_lo <= df.r_ncr).all() and (df.r_lo > 0).all()
    loop = ClosedLoop(mimo, "stuck", "unconstrained")
    x_eq = near_origin_law(loop.ctl).x_eq
    D = df[[f"d_{i}" for i in range(mimo.n)]].to_numpy()
    for d, r_lo, r_hi, r_ncr in zip(D, df.r_lo, df.r_hi, df.r_ncr, strict=True):
        x, _, _ = plain_run(loop, r_lo * d, 6000, x_eq)  # the boundary point converges when simulated plainly
        assert np.abs(x - x_eq).max() < 1e-9
        if r_hi < r_ncr:  # a run was seen to diverge there: the plain simulation diverges too
            x, _, _ = plain_run(loop, r_hi * d, 6000, x_eq)
            assert np.abs(loop.ncr.W @ x).max() > 1e6
