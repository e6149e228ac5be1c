"""What the controller believes: the true plant apart from the controller's design, and a detection delay.

Truth here is analytic (the scalar plant's null-controllable intervals), the step-by-step loop, and long
independent simulations (:func:`doa.simulation.runs.simulate`) of every verdict the certificates give.
"""

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from doa import EstimateConfig, estimate
from doa.cli.app import app
from doa.controllers import make_controller
from doa.core.errors import DoaError
from doa.estimator.batch import prepare
from doa.estimator.bisection import CONVERGED, DIVERGED, search_ray
from doa.estimator.rays import make_rays
from doa.loop.belief import NO_EQUILIBRIUM
from doa.loop.closedloop import ClosedLoop
from doa.plant.step import PlantStep
from doa.simulation.runs import SimulationSpec, simulate


def _estimate(tmp_path, name, **kw):
    base = dict(plant="mimo2x5", faults=("stuck",), rays="grid:3", jobs=1,
                out=str(tmp_path / f"{name}.parquet"))
    return estimate(EstimateConfig(**{**base, **kw}))


def _rows(df):
    return df.drop(columns=["wall_s"]).reset_index(drop=True)


def test_zero_delay_and_explicit_true_belief_give_todays_rows(tmp_path):
    """K = 0 is the default configuration (same hash); believed == true fault gives the same rows."""
    base = _estimate(tmp_path, "base")
    k0 = _estimate(tmp_path, "k0", detection_delay=0)
    same = _estimate(tmp_path, "same", believed="stuck")
    assert k0.attrs["config_hash"] == base.attrs["config_hash"]
    assert same.attrs["config_hash"] != base.attrs["config_hash"]  # a set belief is part of the hash
    pd.testing.assert_frame_equal(_rows(k0), _rows(base))
    pd.testing.assert_frame_equal(_rows(same), _rows(base))
    assert (base.believed == "stuck").all() and (base.detection_delay == 0).all()
    rec = prepare(EstimateConfig(plant="mimo2x5", faults=("stuck",), rays="grid:6")).record
    assert not {"believed", "detection_delay", "rates"} & set(rec)  # existing hashes stay valid


def _scalar_rays(tmp_path, plant, controller, fault, **kw):
    dirs = tmp_path / "dirs.csv"
    dirs.write_text("1\n-1\n")
    return estimate(EstimateConfig(plant=str(plant), faults=(fault,), controllers=(controller,),
                                   rays="grid:2", directions=str(dirs), jobs=1,
                                   out=str(tmp_path / "s.parquet"), **kw))


@pytest.mark.parametrize("controller", ["fca", "standard"])
def test_scalar_plant_believed_stuck_on_a_healthy_plant(tmp_path, scalar_plant_file, controller):
    """A controller designed for u3 stuck at 0.5 on a healthy scalar plant has its own domain.

    x+ = 1.5 x + u1 + u2 + u3; it holds u3 at 0.5 itself: its domain is its own NCR (-5, 3), while r_ncr
    is the healthy plant's (-6, 6).
    """
    plant = scalar_plant_file(lam=1.5, N=5, Q=1000.0)
    tol = 1e-3
    df = _scalar_rays(tmp_path, plant, controller, "none", believed="stuck")
    for (_, row), r_true, r_ncr in zip(df.iterrows(), (3.0, 5.0), (6.0, 6.0), strict=True):
        assert row.status == "ok" and row.believed == "stuck"
        assert row.r_ncr == pytest.approx(r_ncr, rel=1e-12)
        assert r_true * (1 - 2 * tol) <= row.r_lo <= r_true


@pytest.mark.parametrize("K", [1, 5])
def test_scalar_plant_detection_delay_keeps_the_saturated_domain(tmp_path, scalar_plant_file, K):
    """Plant stuck, the none design for K samples: the domain stays (-5, 3).

    Near the boundary both designs saturate the same way (u1 = u2 = -sign(x), u3 applied at 0.5), so
    nothing changes there.
    """
    plant = scalar_plant_file(lam=1.5, N=5, Q=1000.0)
    df = _scalar_rays(tmp_path, plant, "standard", "stuck", detection_delay=K)
    for (_, row), r_true in zip(df.iterrows(), (3.0, 5.0), strict=True):
        assert row.status == "ok" and row.detection_delay == K
        assert r_true * (1 - 2e-3) <= row.r_lo <= r_true


def test_scalar_plant_unknown_stuck_actuator_has_no_equilibrium(tmp_path, scalar_plant_file):
    """u3 stuck at 0.5 and a controller that believes none: no equilibrium at the origin.

    x = 0 goes to 0.5 (analytic), so no state converges to the origin; every row says so, r_lo = r_hi = 0.
    """
    plant = scalar_plant_file(lam=1.5, N=5, Q=1000.0)
    df = _scalar_rays(tmp_path, plant, "fca", "stuck", believed="none")
    assert (df.status == NO_EQUILIBRIUM).all() and (df.r_lo == 0).all() and (df.r_hi == 0).all()
    assert (df.n_sims == 0).all()


@pytest.mark.parametrize("controller", ["fca", "standard"])
def test_mimo_unknown_stuck_actuator_is_an_explicit_status_and_never_converges(mimo, controller):
    """Plant stuck, controller believes none: every ray no_equilibrium; long runs settle off the origin."""
    loop = ClosedLoop(mimo, "stuck", controller, believed="none")
    assert loop.status == NO_EQUILIBRIUM and loop.cert is None
    rays = make_rays("grid:4", mimo.C, 0, (0, 1), None)
    for d in rays.D:
        res = search_ray(loop, d)
        assert res.status == NO_EQUILIBRIUM and res.r_lo == 0.0
    # long runs of the loop from small states settle at an offset, never at the origin
    for x0 in (np.zeros(mimo.n), 0.1 * rays.D[1], 1.0 * rays.D[2]):
        rec = simulate(SimulationSpec(mimo, controller, "stuck", x0, 3000, believed="none"))
        x_end = np.array(rec.attrs["x_final"])
        assert np.linalg.norm(x_end) > 1e-2
        assert loop.run_steps(x0, 3000)[0] != CONVERGED


def _check_verdicts(plant, loop, controller, fault, believed, K, radii, rays):
    """Every converged verdict converges in a long independent simulation; every diverged one grows."""
    seen = set()
    for d in rays.D:
        res = search_ray(loop, d)
        assert res.status in ("ok", "capped"), res.status
        for frac in radii:
            x0 = frac * res.r_lo * d if frac <= 1 else frac * res.r_hi * d
            out, _ = loop.run(x0)
            assert out == loop.run_steps(x0)[0]
            seen.add(out)
            rec = simulate(SimulationSpec(plant, controller, fault, x0, 4000, believed=believed,
                                          detection_delay=K, blowup=1e6))
            x_end = np.array(rec.attrs["x_final"])
            if out == CONVERGED:
                assert rec.attrs["final_status"] == "solved"
                assert np.linalg.norm(x_end) <= 1e-6 * max(1.0, np.linalg.norm(x0))
            elif out == DIVERGED:
                grew = np.linalg.norm(x_end) > 1e3 * np.linalg.norm(x0)
                assert rec.attrs["final_status"] == "blew_up" or grew
    return seen


# standard MPC runs in the slow set: fca checks the same verdicts on those beliefs ([fca-none-stuck-0],
# [fca-none-tighter-3] of this test), with the late stuck design ([fca-stuck-stuck-5]: the same belief and
# delay) and on a faulty plant believed healthy (slow: the fast twin of [standard-tighter-none-0] is
# tests/loop/test_belief.py::test_wrong_or_late_belief_verdicts_hold_in_long_simulations[fca-tighter-none-0])
@pytest.mark.parametrize("controller, fault, believed, K", [
    ("fca", "tighter", "none", 0), ("fca", "none", "stuck", 0), ("fca", "none", "tighter", 3),
    ("fca", "stuck", "stuck", 5), pytest.param("standard", "tighter", "none", 0, marks=pytest.mark.slow),
    pytest.param("standard", "stuck", "stuck", 5, marks=pytest.mark.slow),
    pytest.param("standard", "none", "stuck", 0, marks=pytest.mark.slow),
    pytest.param("standard", "none", "tighter", 3, marks=pytest.mark.slow)])
def test_wrong_or_late_belief_verdicts_hold_in_long_simulations(mimo, fault, believed, K, controller):
    """Converged and diverged verdicts at and around r_lo agree with 4000-step independent simulations."""
    loop = ClosedLoop(mimo, fault, controller, believed=believed, detection_delay=K)
    assert loop.status is None
    rays = make_rays("sphere:2", mimo.C, 3, (0, 1), None)
    seen = _check_verdicts(mimo, loop, controller, fault, believed, K, (0.5, 1.0, 1.05), rays)
    assert CONVERGED in seen


def test_the_divergence_bound_is_the_true_attainable_set(mimo):
    """r_ncr of a wrong belief or a delay comes from the true attainable set {B_eff u: u in the box}.

    That is standard MPC's own attainable set (closed form there), and never inside FCA-MPC's own bound.
    """
    rng = np.random.default_rng(0)
    for fault in mimo.faults:
        vr = PlantStep.of(mimo, mimo.fault(fault)).v_range
        std = make_controller("standard", mimo, mimo.fault(fault))
        for c in rng.normal(size=(20, mimo.d)):
            assert np.allclose(vr(c), std.v_range(c), rtol=1e-12, atol=1e-12)
    rays = make_rays("sphere:16", mimo.C, 0, (0, 1), None)
    own = ClosedLoop(mimo, "tighter", "fca")
    late = ClosedLoop(mimo, "tighter", "fca", detection_delay=2)
    true = ClosedLoop(mimo, "tighter", "standard")
    for d in rays.D:
        assert late.ncr.radius(d) == pytest.approx(true.ncr.radius(d), rel=1e-9)
        assert own.ncr.radius(d) <= late.ncr.radius(d) * (1 + 1e-9)


def test_delay_runs_the_none_design_first(mimo):
    """simulate: the none design for K samples, then the true one; K = 0 is the record of no delay."""
    rec = simulate(SimulationSpec(mimo, "fca", "stuck", np.zeros(mimo.n), 12, detection_delay=4))
    assert rec.attrs["designs"] == [(0, "none"), (4, "stuck")]
    # the none design commands u2 = 0 at rest while the plant holds it at 0.5
    assert rec.ucmd_1.iloc[0] == 0.0 and rec.u_1.iloc[0] == 0.5
    rec0 = simulate(SimulationSpec(mimo, "fca", "stuck", np.ones(mimo.n), 30))
    rec1 = simulate(SimulationSpec(mimo, "fca", "stuck", np.ones(mimo.n), 30, detection_delay=0))
    pd.testing.assert_frame_equal(rec0.drop(columns="solve_us"), rec1.drop(columns="solve_us"))


@pytest.mark.parametrize("kw, field", [({"detection_delay": -1}, "detection_delay"),
                                       ({"detection_delay": 1.5}, "detection_delay"),
                                       ({"believed": "nope"}, "nope")])
def test_bad_belief_inputs_are_one_line_errors(mimo, kw, field):
    """A negative or fractional delay and an unknown believed fault name the field and value."""
    with pytest.raises(DoaError, match=field):
        ClosedLoop(mimo, "stuck", "fca", **kw)
    with pytest.raises(DoaError, match=field):
        prepare(EstimateConfig(plant="mimo2x5", faults=("stuck",), rays="grid:4", **kw))


def test_cli_believed_fault_and_delay(tmp_path):
    """Run doa estimate --believed-fault --detection-delay: the columns and statuses; a bad name exits 2."""
    out = tmp_path / "b.parquet"
    res = CliRunner().invoke(app, ["estimate", "--fault", "stuck", "--believed-fault", "none",
                                   "--rays", "grid:4", "--controller", "fca", "--detection-delay", "2",
                                   "--jobs", "1", "--quiet",
                                   "--no-figure", "--out", str(out)])
    assert res.exit_code == 0, res.output
    df = pd.read_parquet(out)
    assert (df.status == NO_EQUILIBRIUM).all() and (df.believed == "none").all()
    assert (df.detection_delay == 2).all()
    res = CliRunner().invoke(app, ["estimate", "--fault", "stuck", "--believed-fault", "nope", "--quiet"])
    assert res.exit_code == 2 and "doa: error:" in res.output and "nope" in res.output


def certified_states(loop, rng, n_dirs=40, scales=np.geomspace(1e-2, 1e3, 30), rate_ok=None):
    """States the loop's terminal certificate accepts (in X_free, roll-out into the ellipsoid)."""
    out = []
    for d in rng.normal(size=(n_dirs, loop.plant.n)):
        d /= np.linalg.norm(d)
        for s in scales:
            x = s * d
            if loop.cert.in_free(x) and (rate_ok is None or rate_ok(x)) and loop.cert.certifies(x)[0]:
                out.append(x)
    return out


def follows_linear_law(plant, loop, controller, fault, believed, x0, steps=40, **kw):
    """Check that the true closed loop from ``x0`` equals the certificate's linear law and never clips."""
    rec = simulate(SimulationSpec(plant, controller, fault, x0, steps, believed=believed, **kw))
    X = rec[[f"x_{i}" for i in range(plant.n)]].to_numpy()
    x, err = x0.copy(), 0.0
    for t in range(steps):
        err = max(err, np.abs(X[t] - x).max() / (1 + np.abs(x0).max()))
        x = loop.cert.A_cl @ x
    ucmd = rec[[f"ucmd_{i}" for i in range(plant.m)]].to_numpy()
    u = rec[[f"u_{i}" for i in range(plant.m)]].to_numpy()
    return err, np.abs(ucmd - u).max()


# standard MPC with a healthy plant believed faulty runs in the slow set: fca checks the same theorem on that
# case, standard MPC on the believed-healthy case; fca on that case too ([standard-tighter-none] checks it);
# fca with the tighter belief too (slow: the fast twin of [fca-none-tighter] is tests/loop/test_belief.py::
# test_certified_states_follow_the_true_linear_law[fca-none-stuck], a healthy plant believed faulty)
@pytest.mark.parametrize("controller, fault, believed", [
    pytest.param("fca", "tighter", "none", marks=pytest.mark.slow), ("fca", "none", "stuck"),
    pytest.param("fca", "none", "tighter", marks=pytest.mark.slow),
    ("standard", "tighter", "none"),
    pytest.param("standard", "none", "stuck", marks=pytest.mark.slow),
    pytest.param("standard", "none", "tighter", marks=pytest.mark.slow)])
def test_certified_states_follow_the_true_linear_law(mimo, fault, believed, controller):
    """The theorem behind the wrong-belief terminal set, against the independent simulator.

    From every certified state the believed controller on the true plant is the linear law A_cl_true (QP
    unconstrained, true clip inactive), at states from deep inside to the edge of the certified set.
    """
    loop = ClosedLoop(mimo, fault, controller, believed=believed)
    xs = certified_states(loop, np.random.default_rng(1))
    assert len(xs) > 20
    for x0 in xs[::5]:
        err, clip = follows_linear_law(mimo, loop, controller, fault, believed, x0)
        assert err < 1e-8 and clip < 1e-9
