"""The estimate: an analytic oracle, the bracket invariant, bisection counts, determinism, the smoke job."""

import math

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from doa import EstimateConfig, estimate
from doa.cli.app import app
from doa.estimator.bisection import CONVERGED, DIVERGED, ClosedLoop
from doa.plant.model import load_plant
from doa.results.schema import read_results

from ..conftest import REPO


@pytest.mark.parametrize("fault, expected", [("none", (6.0, 6.0)), ("stuck", (3.0, 5.0))])
@pytest.mark.parametrize("controller", ["fca", "standard"])
def test_analytic_oracle_scalar_antistable_plant(tmp_path, scalar_plant_file, fault, expected, controller):
    """x+ = 1.5 x + v, v = u1+u2+u3, |u| <= 1: an aggressive MPC saturates, so its domain is the NCR.

    none: v in [-3, 3], NCR = (-6, 6).  Actuator 3 stuck at 0.5: v in [-1.5, 2.5], NCR = (-5, 3).
    """
    plant = scalar_plant_file(lam=1.5, N=5, Q=1000.0)
    dirs = tmp_path / "dirs.csv"
    dirs.write_text("1\n-1\n")
    tol = 1e-3
    df = estimate(EstimateConfig(plant=str(plant), faults=(fault,), controllers=(controller,), rays="grid:2",
                                 directions=str(dirs), tol=tol, jobs=1, out=str(tmp_path / "r.parquet")))
    for (_, row), r_true in zip(df.iterrows(), expected, strict=True):
        assert row.status == "ok"
        assert row.r_ncr == pytest.approx(r_true, rel=1e-12)
        assert r_true * (1 - tol) <= row.r_lo <= r_true
        assert row.r_hi - row.r_lo <= tol * row.r_hi


@pytest.fixture(scope="module")
def stuck_estimate(tmp_path_factory):
    out = tmp_path_factory.mktemp("est") / "stuck.parquet"
    cfg = EstimateConfig(plant="mimo2x5", faults=("stuck",), rays="grid:8", tol=1e-3, jobs=2, out=str(out))
    return cfg, estimate(cfg)


def test_bracket_invariant_and_bisection_count(stuck_estimate):
    cfg, df = stuck_estimate
    mimo = load_plant("mimo2x5")
    loops = {c: ClosedLoop(mimo, "stuck", c) for c in cfg.controllers}
    for _, row in df.iterrows():
        assert row.status == "ok"
        d = row[[f"d_{i}" for i in range(mimo.n)]].to_numpy(float)
        loop = loops[row.controller]
        assert 0 < row.r_lo < row.r_hi <= row.r_ncr
        assert row.r_hi - row.r_lo <= cfg.tol * row.r_hi
        assert loop.run(row.r_lo * d)[0] == CONVERGED
        if row.r_hi < row.r_ncr:
            assert loop.run(row.r_hi * d)[0] == DIVERGED
        width0 = row.r_ncr if np.isfinite(row.r_ncr) else row.r_hi  # doubling leaves a width <= r_hi
        assert row.n_bisect <= math.ceil(math.log2(width0 / (cfg.tol * row.r_hi))) + 1
        np.testing.assert_allclose(row[[f"x_{i}" for i in range(mimo.n)]].to_numpy(float), row.r_lo * d)
        np.testing.assert_allclose(row[["y_0", "y_1"]].to_numpy(float), mimo.C @ (row.r_lo * d))


def test_jobs_1_and_2_give_identical_rows(stuck_estimate, tmp_path):
    cfg, df2 = stuck_estimate
    df1 = estimate(EstimateConfig(**{**cfg.__dict__, "jobs": 1, "out": str(tmp_path / "one.parquet")}))
    pd.testing.assert_frame_equal(df1.drop(columns="wall_s"), df2.drop(columns="wall_s"))


def test_rerun_computes_nothing_and_metadata_is_stored(stuck_estimate):
    cfg, df = stuck_estimate
    seen = []
    again = estimate(cfg, progress=lambda done, total: seen.append((done, total)))
    assert seen == [(16, 16)]
    pd.testing.assert_frame_equal(again, df)
    meta = read_results(cfg.out).attrs
    assert meta["plant_hash"] == load_plant("mimo2x5").content_hash
    assert meta["config"]["tol"] == cfg.tol and meta["config"]["rays"] == "grid:8"
    assert meta["version"] and meta["seed"] == "0"


def test_smoke_job_through_the_cli(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    res = CliRunner().invoke(app, ["run", str(REPO / "jobs" / "smoke.toml"), "--quiet", "--no-figure",
                                   "--out", "results/smoke.parquet"])
    assert res.exit_code == 0, res.output
    df = read_results(tmp_path / "results" / "smoke.parquet")
    assert len(df) == 3 * 2 * 8
    assert set(df.status) <= {"ok", "capped"}
    assert np.isinf(df.r_ncr[df.status == "capped"]).all()  # capped only where the NCR gives no bound
    assert (df.r_lo[df.status == "capped"] >= 1e6).all()
    res = CliRunner().invoke(app, ["plot", "results/smoke.parquet", "--out-dir", "figs"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "figs" / "doa-smoke-stuck.png").stat().st_size > 0  # named after the results file
    assert (tmp_path / "figs" / "doa-smoke-summary.md").read_text().count("|") > 10


def test_sphere_rays_are_deterministic_and_unit():
    from doa.estimator.rays import make_rays

    mimo = load_plant("mimo2x5")
    a = make_rays("sphere:16", mimo.C, seed=3)
    b = make_rays("sphere:16", mimo.C, seed=3)
    c = make_rays("sphere:16", mimo.C, seed=4)
    np.testing.assert_array_equal(a.D, b.D)
    assert not np.allclose(a.D, c.D)
    np.testing.assert_allclose(np.linalg.norm(a.D, axis=1), 1.0)


def test_grid_rays_map_to_the_output_circle():
    from doa.estimator.rays import make_rays

    mimo = load_plant("mimo2x5")
    r = make_rays("grid:12", mimo.C)
    Y = r.D @ mimo.C.T
    ang = np.arctan2(Y[:, 1], Y[:, 0]) % (2 * np.pi)
    np.testing.assert_allclose(ang, r.theta, atol=1e-12)


def test_domain_scales_with_the_limits(tmp_path):
    """Theory: the plant is linear and the QP homogeneous, so halving every limit ([-1,1] -> [-0.5,0.5])
    halves every radius (r_ncr exactly, r_lo to the bisection tolerance)."""
    df = estimate(EstimateConfig(plant="mimo2x5", faults=("none", "tighter"), rays="grid:3", tol=1e-3, jobs=2,
                                 out=str(tmp_path / "scale.parquet")))
    wide = df[df.status == "ok"].pivot_table(index=["controller", "ray"], columns="fault",
                                             values=["r_lo", "r_ncr"])
    np.testing.assert_allclose(wide["r_ncr"]["tighter"], 0.5 * wide["r_ncr"]["none"], rtol=1e-12)
    np.testing.assert_allclose(wide["r_lo"]["tighter"], 0.5 * wide["r_lo"]["none"], rtol=2e-3)


def test_summary_compares_controllers_on_common_rays():
    from doa.results.metrics import shoelace, summarize

    square = np.array([[1, 0], [0, 1], [-1, 0], [0, -1]], float)
    assert shoelace(square) == pytest.approx(2.0)
    rows = []
    for ctl, scale in (("fca", 1.0), ("standard", 2.0)):
        for r, (th, pt) in enumerate(zip(np.arange(4) * np.pi / 2, square, strict=True)):
            capped = ctl == "standard" and r == 0
            rows.append({"plant": "p", "fault": "f", "controller": ctl, "ray": r, "theta": th,
                         "r_lo": 1e6 if capped else scale, "r_hi": np.inf if capped else 1.001 * scale,
                         "r_ncr": np.inf if capped else 4.0, "status": "capped" if capped else "ok",
                         "n_sims": 1, "n_steps": 1,
                         "y_0": pt[0] * (1e6 if capped else scale), "y_1": pt[1] * (1e6 if capped else scale),
                         "yncr_0": np.nan if capped else 4 * pt[0],
                         "yncr_1": np.nan if capped else 4 * pt[1]})
    s = summarize(pd.DataFrame(rows)).set_index("controller")
    assert s.loc["standard", "area_lower_bound"] and not s.loc["fca", "area_lower_bound"]
    assert s.loc["fca", "area_common"] == pytest.approx(1.0)  # triangle of rays 1, 2, 3
    assert s.loc["fca", "area_fca_over_standard"] == pytest.approx(0.25)
    assert s.loc["fca", "frac_fca_gt_standard"] == pytest.approx(0.0)
    assert s.loc["fca", "mean_r_over_ncr"] == pytest.approx(0.25)
    assert s.loc["fca", "n_sims"] == 4 and s.loc["standard", "n_steps"] == 4


def test_estimate_cli_writes_figures_named_after_the_results(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for rays in ("grid:4", "sphere:4"):
        out = f"results/{rays.replace(':', '')}.parquet"
        res = CliRunner().invoke(app, ["estimate", "--fault", "stuck", "--rays", rays, "--tol", "0.1",
                                       "--jobs", "1",
                                       "--out", out, "--quiet"])
        assert res.exit_code == 0, res.output
    for stem in ("grid4", "sphere4"):  # two estimates in one folder keep their own figures
        assert (tmp_path / "results" / f"doa-{stem}-stuck.png").stat().st_size > 0


def test_bounded_orbit_does_not_stop_the_search():
    """ADMIRE, tighter limits, standard MPC, ray 0 of sphere:64 (once ``undecided`` with r_lo = 0).

    The run at r_ncr / 2 settles at an equilibrium other than the origin.  Now the ray has a certified
    r_lo > 0 and the recorded r_bounded is a radius whose orbit is a fixed point away from the origin; the
    recurrence test that judged it is a heuristic, so the ray is ``orbit_heuristic`` (decided by the
    terminal set below and the cycle test above), not ``ok``.
    """
    from doa.estimator.bisection import search_ray
    from doa.estimator.rays import make_rays
    from doa.loop.orbits import period

    plant = load_plant("admire")
    loop = ClosedLoop(plant, "tighter", "standard")
    d = make_rays("sphere:64", plant.C, seed=0).D[0]
    res = search_ray(loop, d)
    assert res.status == "orbit_heuristic" and 0 < res.r_lo < res.r_hi <= res.r_ncr
    assert res.decided_by == "terminal_set/cycle_test"
    assert res.r_hi - res.r_lo <= 1e-3 * res.r_hi
    assert res.r_bounded == res.r_hi
    assert loop.run(res.r_lo * d)[0] == CONVERGED or loop.classify()[0] == CONVERGED
    assert loop.run(res.r_bounded * d)[0] == "undecided"
    out, X = loop.orbit(loop.x_end, 200)
    assert out == "undecided" and period(X) >= 1
    x = X[-1]  # a fixed point or cycle of the true closed loop, outside the terminal set
    assert x @ loop.cert.P @ x > loop.cert.gamma
