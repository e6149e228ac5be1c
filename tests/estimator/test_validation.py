"""The estimator against exact answers: dense radial scans, the exact NCR slab, an independent simulation."""

import itertools
from types import SimpleNamespace

import numpy as np
import piqp
import pytest

from doa.core.errors import DoaError
from doa.estimator.bisection import search_ray
from doa.estimator.rays import make_rays
from doa.estimator.validation import exact_ncr_radius, ncr_check, radial_scan, scan_ray, scan_summary
from doa.loop.closedloop import CONVERGED, DIVERGED, ClosedLoop
from doa.plant.model import load_plant

# ----------------------------------------------------------------------------------- dense radial scan


class _PatternLoop:
    """A closed loop whose outcome is a known function of the radius (to test the scan's bookkeeping)."""

    max_steps = 10

    def __init__(self, converging, r_ncr):
        self.converging = converging
        self.ncr = SimpleNamespace(radius=lambda d: r_ncr)

    def run(self, x0, budget=None):
        return (CONVERGED if self.converging(float(np.linalg.norm(x0))) else DIVERGED), 1


def test_scan_finds_a_hole_in_the_converging_set():
    """Converging on [0, 1) and [1.5, 2), NCR bound 3: not an interval, the hole is 0.5 wide."""
    loop = _PatternLoop(lambda r: r < 1.0 or 1.5 <= r < 2.0, 3.0)
    s = scan_ray(loop, np.array([1.0, 0.0]), n_radii=300)
    dr = 3.0 / 300
    assert not s["interval"]
    assert s["gap"] == pytest.approx(0.5, abs=dr)
    assert s["r_first_fail"] == pytest.approx(1.0, abs=dr)
    assert s["r_last_conv"] == pytest.approx(1.0, abs=dr)
    assert s["n_conv"] == pytest.approx(300 * (1.5 / 3.0), abs=2)


def test_scan_of_an_interval_ray_agrees_with_the_bisection():
    """Converging on [0, 1.7), NCR bound 3: an interval, and the bisection brackets 1.7 as the scan does."""
    loop = _PatternLoop(lambda r: r < 1.7, 3.0)
    s = scan_ray(loop, np.array([0.0, 1.0]), n_radii=200)
    assert s["interval"] and s["gap"] == 0.0 and s["bracket_agrees"]
    assert s["r_first_fail"] == pytest.approx(1.7, abs=3.0 / 200)
    assert s["r_lo"] == pytest.approx(1.7, rel=1e-3)


def test_scalar_antistable_domain_fills_the_ncr(scalar_plant_file):
    """x+ = 1.5 x + v, |u_i| <= 1: an aggressive MPC fills the NCR (-6, 6): all scanned radii converge."""
    plant = load_plant(scalar_plant_file(lam=1.5, N=5, Q=1000.0))
    df = radial_scan(plant, "none", "standard", np.array([[1.0], [-1.0]]), n_radii=60)
    assert (df.n_conv == 60).all() and df.interval.all() and df.bracket_agrees.all()
    np.testing.assert_allclose(df.r_first_fail, 6.0, rtol=1e-12)  # the NCR bound closes the scan


@pytest.mark.parametrize("controller", ["fca", "standard"])
def test_mimo_scan_brackets_agree_on_interval_rays(mimo, controller):
    """On every ray whose converging set is an interval, the bisection brackets the boundary the scan sees."""
    D = make_rays("sphere:4", mimo.C, seed=3).D
    df = radial_scan(mimo, "stuck", controller, D, n_radii=40)
    summ = scan_summary(df).iloc[0]
    assert summ.n_rays == 4
    assert df[df.interval].bracket_agrees.all()
    assert summ.frac_not_interval == pytest.approx((~df.interval).mean())
    assert ((df.n_conv + df.n_diverged + df.n_undecided + df.n_failed) == 40).all()


def test_radial_scan_rejects_bad_directions(mimo):
    """A direction of the wrong width or a zero direction is a one-line error."""
    with pytest.raises(DoaError, match="width"):
        radial_scan(mimo, "none", "fca", np.ones((1, 3)))
    with pytest.raises(DoaError, match="row 0"):
        radial_scan(mimo, "none", "fca", np.zeros((1, mimo.n)))


# ------------------------------------------------------------------------------- the exact NCR slab


@pytest.mark.parametrize("lam, expected", [(1.5, 6.0), (-2.0, 3.0)])
def test_exact_ncr_of_a_scalar_mode_by_hand(scalar_plant_file, lam, expected):
    """Scalar x+ = λx + v with v = u1+u2+u3 in [-3, 3].

    λ = 1.5: (-3/0.5, 3/0.5) = (-6, 6).  λ = -2: ((2(-3) - 3)/3, (2(3) + 3)/3) = (-3, 3).
    """
    plant = load_plant(scalar_plant_file(lam=lam, N=5, Q=1000.0))
    for admissible in ("attainable", "feasible"):  # three equal actuators: P is the attainable set here
        r = exact_ncr_radius(plant, "none", np.array([[1.0], [-1.0]]), admissible)
        np.testing.assert_allclose(r, [expected, expected], rtol=1e-12)


# the plant's own and the tighter limits run in the slow set (slow: the fast twin is
# tests/estimator/test_validation.py::test_mimo_ncr_is_the_exact_slab[stuck], the same slab with a stuck
# actuator's offset)
@pytest.mark.parametrize("fault", [pytest.param("none", marks=pytest.mark.slow),
                                   pytest.param("tighter", marks=pytest.mark.slow), "stuck"])
def test_mimo_ncr_is_the_exact_slab(mimo, fault):
    """mimo2x5 has one real anti-stable pole (1.07): its NCR is a slab, known in closed form.

    The estimator's r_ncr is the slab's radius for each controller's own admissible set (to 1e-9), FCA's
    lies inside the attainable set's (every controller's bound), and no r_lo exceeds it.
    """
    D = np.vstack([make_rays("grid:8", mimo.C).D, make_rays("sphere:4", mimo.C, seed=1).D])
    for controller in ("fca", "standard"):
        df = ncr_check(mimo, fault, controller, D)
        finite = np.isfinite(df.r_exact_own)
        assert finite.sum() == 10  # every sphere ray and all grid rays but θ = 0, π excite the mode
        np.testing.assert_array_equal(np.isfinite(df.r_ncr), finite)
        assert (df.ncr_rel_err[finite] <= 1e-9).all()
        assert df.r_lo_below.all()
        assert (df.r_exact_own <= df.r_exact_attainable * (1 + 1e-12)).all()
        if controller == "standard":
            np.testing.assert_allclose(df.r_exact_own, df.r_exact_attainable, rtol=0)


def test_exact_ncr_refuses_a_plant_without_a_single_real_mode():
    """The planar robot (double integrators: eigenvalues 1) has no closed-form slab."""
    with pytest.raises(DoaError, match="one real anti-stable"):
        exact_ncr_radius(load_plant("planar_robot"), "none", np.eye(load_plant("planar_robot").n)[:1])


# ------------------------------------------------------------ ADMIRE against an independent simulation

X0_DEG = np.array([5.0, 5.0, 20.0, 10.0, 5.0])  # Example 1's x0 (jobs/example1-admire.toml), all 5 states


class PlainMPC:
    """FCA-MPC or standard MPC of eq. 16 built here with numpy from A, B_v, C, B, N, Q, R; piqp every step.

    The stacked states ``X = Phi x + Gam Z + Xw`` come from a forward recursion, the cost is the plain sum
    ``sum_j y_j'Q y_j + (z_j - z*)'R(z_j - z*)`` and every constraint is one-sided, ``G z <= h``.
    """

    def __init__(self, plant, fault_name, controller):
        f = plant.fault(fault_name)
        df = plant.defaults
        A, Bv, C, B, N = plant.A, plant.Bv, plant.C, plant.B, df.N
        n = A.shape[0]
        self.lo, self.hi = f.pinned()
        h = f.healthy
        u_st = f.u_stuck
        v_st = B[:, ~h] @ u_st[~h]
        Bh = B[:, h]
        self.A, self.Bu = A, Bv @ B
        if controller == "fca":  # decide v; u = F(v - v_st) on healthy actuators, F = W^-1 B'(B W^-1 B')^-1
            W = df.W_p[np.ix_(h, h)]
            Fh = np.linalg.solve(W, Bh.T) @ np.linalg.inv(Bh @ np.linalg.solve(W, Bh.T))
            self.F = np.zeros((B.shape[1], B.shape[0]))
            self.F[h] = Fh
            self.u0 = u_st.copy()
            self.u0[h] = -Fh @ v_st
            Bin, w, R, z_star = Bv, np.zeros(n), df.R_v, np.zeros(B.shape[0])
            Gj = np.vstack([Fh, -Fh])
            hj = np.concatenate([self.hi[h] - self.u0[h], self.u0[h] - self.lo[h]])
        else:  # decide the healthy u; stuck ones push B_v v_st; input cost on u - u*, B_sa u* = -v_st
            Rh = df.R_u[np.ix_(h, h)]
            z_star = -np.linalg.solve(Rh, Bh.T) @ np.linalg.solve(Bh @ np.linalg.solve(Rh, Bh.T), v_st)
            self.F = np.zeros((B.shape[1], int(h.sum())))
            self.F[np.flatnonzero(h), np.arange(int(h.sum()))] = 1.0
            self.u0 = u_st.copy()
            Bin, w, R = Bv @ Bh, Bv @ v_st, Rh
            Gj = np.vstack([np.eye(int(h.sum())), -np.eye(int(h.sum()))])
            hj = np.concatenate([self.hi[h], -self.lo[h]])
        p = Bin.shape[1]
        Phi, Gam, Xw = np.zeros((N * n, n)), np.zeros((N * n, N * p)), np.zeros(N * n)
        xP, xG, xw = np.eye(n), np.zeros((n, N * p)), np.zeros(n)
        for j in range(N):  # x_{j+1} = A x_j + Bin z_j + w
            xP, xG, xw = A @ xP, A @ xG, A @ xw + w
            xG[:, j * p:(j + 1) * p] += Bin
            Phi[j * n:(j + 1) * n], Gam[j * n:(j + 1) * n], Xw[j * n:(j + 1) * n] = xP, xG, xw
        Cb = np.kron(np.eye(N), C)
        Qb = np.kron(np.eye(N), df.Q)
        Rb = np.kron(np.eye(N), R)
        CG = Cb @ Gam
        self.P = 2 * (CG.T @ Qb @ CG + Rb)
        self.cx = 2 * CG.T @ Qb @ Cb @ Phi
        self.c0 = 2 * CG.T @ Qb @ Cb @ Xw - 2 * Rb @ np.tile(z_star, N)
        G = np.kron(np.eye(N), Gj)
        self.p = p
        self.solver = piqp.DenseSolver()
        self.solver.settings.verbose = False
        self.solver.settings.eps_abs = 1e-11
        self.solver.settings.eps_rel = 1e-13
        self.solver.setup(np.asfortranarray(self.P), self.c0, None, None, np.asfortranarray(G),
                          np.full(G.shape[0], -np.inf), np.tile(hj, N), None, None)

    def u(self, x):
        """Solve the QP at ``x`` with piqp and return the (unclipped) actuator commands."""
        self.solver.update(c=self.cx @ x + self.c0)
        status = self.solver.solve()
        assert status == piqp.PIQP_SOLVED, status
        return self.F @ self.solver.result.x[: self.p] + self.u0

    def converges(self, x0, steps=3000):
        """Long plain run: True when |x| < 1e-8, False when |x| > 1e3 |x0| or the steps run out."""
        x = np.array(x0, dtype=float)
        big = 1e3 * np.linalg.norm(x0)
        for _ in range(steps):
            nx = np.linalg.norm(x)
            if nx < 1e-8:
                return True
            if nx > big:
                return False
            x = self.A @ x + self.Bu @ np.clip(self.u(x), self.lo, self.hi)
        return False


class PlainUnconstrainedQP(PlainMPC):
    """Unconstrained MPC + QCAT's WLS allocator, built here: ``v_d`` the first move of the unconstrained
    minimiser of FCA-MPC's cost, then ``min |u|^2 + gamma |B u - v_d|^2`` over the pinned box, by piqp."""

    def __init__(self, plant, fault_name, gamma=1e6):
        super().__init__(plant, fault_name, "fca")
        B = plant.fault(fault_name).B_eff(plant.B)
        m, d = B.shape[1], B.shape[0]
        self.d, self.B, self.gamma = d, B, gamma
        self.alloc = piqp.DenseSolver()
        self.alloc.settings.verbose = False
        self.alloc.settings.eps_abs = 1e-12
        self.alloc.settings.eps_rel = 1e-14
        self.alloc.setup(np.asfortranarray(2 * (np.eye(m) + gamma * B.T @ B)), np.zeros(m), None, None, None,
                         None, None, self.lo.copy(), self.hi.copy())

    def u(self, x):
        """``v_d`` from the unconstrained plan, then the WLS allocation inside the box."""
        z = -np.linalg.solve(self.P, self.cx @ x + self.c0)
        v = z[: self.d]
        self.alloc.update(c=-2 * self.gamma * self.B.T @ v)
        status = self.alloc.solve()
        assert status == piqp.PIQP_SOLVED, status
        return self.alloc.result.x.copy()


def plain_scale(ctl, x0, tol=1e-3):
    """Largest s with s x0 converging: doubling from 1, then bisection to ``s_hi - s_lo <= tol s_hi``."""
    s_lo, s_hi = 0.0, 1.0
    while ctl.converges(s_hi * x0):
        s_lo, s_hi = s_hi, 2 * s_hi
    while s_hi - s_lo > tol * s_hi:
        s = 0.5 * (s_lo + s_hi)
        s_lo, s_hi = (s, s_hi) if ctl.converges(s * x0) else (s_lo, s)
    return s_lo


# standard MPC without the tightened limits runs in the slow set (the two longest searches): the same
# comparison runs by default for standard MPC tightened and for FCA-MPC under every fault
@pytest.mark.parametrize("fault, controller", [("tighter", "fca"), ("tighter", "standard"),
                                               ("none", "fca"),
                                               pytest.param("none", "standard", marks=pytest.mark.slow),
                                               ("stuck", "fca"),
                                               pytest.param("stuck", "standard", marks=pytest.mark.slow)])
def test_admire_radius_matches_an_independent_simulation(fault, controller):
    """ADMIRE along Example 1's x0 = (α 5°, β 5°, p 20°/s, q 10°/s, r 5°/s) matches a plain loop to 0.5 %.

    The ray is d = x0/|x0| in the 5-D state space (x0 in radians, every state set), |x0| = 0.4185.
    The estimator's largest stable scale r_lo/|x0| (tol 1e-3) must match, to 0.5 %, the scale a plain loop
    finds: the QP of eq. 16 built here with numpy and solved by piqp at every step, the command clipped to
    the limits, runs of up to 3000 steps (150 s) that converge when |x| < 1e-8 and diverge when
    |x| > 1e3 |x0|, doubled from scale 1 then bisected to the same relative tolerance.  Measured
    (estimator / plain loop): tighter fca 1.0791 / 1.0791, standard 1.2841 / 1.2842; none fca 6.2617 /
    6.2617, standard 7.4081 / 7.4102; stuck (right elevon at -5°) fca 4.2834 / 4.2852, standard
    4.3295 / 4.3281: the largest difference is 0.041 %.
    """
    plant = load_plant("admire")
    x0 = np.deg2rad(X0_DEG)
    d = x0 / np.linalg.norm(x0)
    est = search_ray(ClosedLoop(plant, fault, controller), d, tol=1e-3)
    assert est.status == "ok"
    s_est = est.r_lo / np.linalg.norm(x0)
    s_plain = plain_scale(PlainMPC(plant, fault, controller), x0)
    assert s_est == pytest.approx(s_plain, rel=5e-3)


def test_plain_mpc_is_the_controllers_qp():
    """The plain QP's first move is the controller's: the comparison above compares loops, not problems."""
    plant = load_plant("admire")
    x = 3 * np.deg2rad(X0_DEG)  # constraints active
    for fault, controller in itertools.product(("tighter", "stuck"), ("fca", "standard")):
        loop = ClosedLoop(plant, fault, controller)
        np.testing.assert_allclose(PlainMPC(plant, fault, controller).u(x), loop.ctl.step(x).u, atol=1e-7)


@pytest.mark.parametrize("fault", ["tighter", "none"])
def test_admire_unconstrained_radius_matches_an_independent_simulation(fault):
    """``unconstrained`` (MPC without constraints + the qp allocator) along Example 1's x0, as above.

    The plain loop: the unconstrained minimiser's first move v_d (numpy), then QCAT's WLS allocation
    ``min |u|^2 + 1e6 |B u - v_d|^2`` over the box solved by piqp at every step; same runs, same bisection.
    Measured (estimator / plain loop): tighter 1.3211 / 1.3203, none 7.4164 / 7.4180 (at most 0.06 %).  The
    stuck fault is left out: piqp reports the plain box QP with a pinned actuator (lo = hi) infeasible.
    """
    plant = load_plant("admire")
    x0 = np.deg2rad(X0_DEG)
    d = x0 / np.linalg.norm(x0)
    est = search_ray(ClosedLoop(plant, fault, "unconstrained"), d, tol=1e-3)
    assert est.status == "ok"
    s_est = est.r_lo / np.linalg.norm(x0)
    s_plain = plain_scale(PlainUnconstrainedQP(plant, fault), x0)
    assert s_est == pytest.approx(s_plain, rel=5e-3)
