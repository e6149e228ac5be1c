"""Robust domains against a plant whose robust domain is known exactly (docs/theory.md §14).

``tests/plants/decoupled.toml``: two decoupled scalar modes ``x_i+ = a_i x_i + v_i + w_i``.  Along a mode with
``v_i`` in ``[g_min, g_max]`` and ``w_i`` in ``[-w, w]`` the loop (saturating towards the origin) holds
``x_i`` exactly while ``-(g_max - w)/(a - 1) < x_i < (-g_min - w)/(a - 1)``: the robust domain is that box,
and under a faster true plant the same with ``a_true`` and ``w = 0``.  Per ray the truth is the distance to
the box.
"""

from __future__ import annotations

import numpy as np
import pytest

from doa import EstimateConfig, estimate
from doa.core.errors import DoaError
from doa.loop.closedloop import ClosedLoop
from doa.loop.robust import RobustLoop, RobustTerminalCertificate
from doa.plant.model import load_plant

from ..conftest import REPO

PLANT = str(REPO / "tests" / "plants" / "decoupled.toml")
FAST = str(REPO / "tests" / "plants" / "decoupled_fast.toml")
# the modes' input ranges: fault-free v1 = u1 + u3 in [-2, 2]; actuator 3 stuck at 0.3: v1 in [-0.7, 1.3]
RANGES = {"none": [(-2.0, 2.0), (-1.0, 1.0)], "stuck": [(-0.7, 1.3), (-1.0, 1.0)]}


def truth(d, a, ranges, w):
    """Distance along unit ``d`` to the box ``-(g_max - w)/(a - 1) < x < (-g_min - w)/(a - 1)`` per axis."""
    r = np.inf
    for di, ai, (gmin, gmax), wi in zip(d, a, ranges, w, strict=True):
        if di > 1e-12:
            r = min(r, (-gmin - wi) / (ai - 1) / di)
        elif di < -1e-12:
            r = min(r, (gmax - wi) / (ai - 1) / -di)
    return r


def check_rows(df, a, w, faults, ranges=None):
    """No r_lo above the truth; within 2 % of it on at least 90 % of the rays (per controller and fault).

    ``ranges``: the modes' input ranges per fault (default :data:`RANGES`, the model's).
    """
    ranges = RANGES if ranges is None else ranges
    for (fault, ctl), g in df.groupby(["fault", "controller"]):
        assert fault in faults
        D = g[["d_0", "d_1"]].to_numpy()
        t = np.array([truth(d, a, ranges[fault], w) for d in D])
        r = g.r_lo.to_numpy()
        assert np.all(r <= t * (1 + 1e-9)), (fault, ctl, r / t)
        assert np.mean(r >= 0.98 * t) >= 0.9, (fault, ctl, r / t)


def run(tmp_path, name, **kw):
    cfg = EstimateConfig(plant=PLANT, faults=kw.pop("faults", ("none", "stuck")),
                         rays=kw.pop("rays", "grid:8"), jobs=1, out=str(tmp_path / f"{name}.parquet"), **kw)
    return estimate(cfg)


def test_model_mismatch_decoupled_modes_exact(tmp_path):
    """Designed on a = (1.05, 1.1), run on a = (1.08, 1.15): the domain of the true plant, certified."""
    df = run(tmp_path, "fast", true_plant=FAST, rays="grid:16")
    assert set(df.status) == {"ok"}
    check_rows(df, (1.08, 1.15), (0.0, 0.0), RANGES)


def test_disturbance_decoupled_modes_fast(tmp_path):
    """Both controllers, fault-free and stuck, 8 rays under the gust: never above the truth, within 2 %."""
    df = run(tmp_path, "gust", disturbances=("gust",))
    assert len(df) == 32 and set(df.controller) == {"fca", "standard"}
    # convergence between the robust certificate and the robust NCR is seen by simulation only
    assert set(df.status) == {"ok_simulated"} and set(df.decided_by) == {"simulated/ncr_bound"}
    check_rows(df, (1.05, 1.1), (0.2, 0.1), RANGES)


# fast counterpart: the disturbance_scale = 0.5 point of tests/sweep/test_robust_sweeps.py::
# test_sweep_of_the_robust_knobs (the same closed form, fca, fault-free and stuck)
@pytest.mark.slow
def test_half_scale_disturbance_is_the_half_box(tmp_path):
    """``disturbance_scale = 0.5``: the truth of the box (0.1, 0.05), fault-free and stuck."""
    df = run(tmp_path, "half", disturbances=("gust",), disturbance_scale=0.5, controllers=("fca",))
    check_rows(df, (1.05, 1.1), (0.1, 0.05), RANGES)


@pytest.mark.slow
def test_disturbance_decoupled_modes_exact(tmp_path):
    """Both controllers, fault-free and stuck, 32 rays each, under the gust."""
    df = run(tmp_path, "gust", disturbances=("gust",), rays="grid:32")
    check_rows(df, (1.05, 1.1), (0.2, 0.1), RANGES)


def test_ray_is_certified_only_when_every_converging_run_was_certified_at_x0():
    """``certified`` (read by the bisection) follows the current ray's runs: terminal_set vs simulated."""
    plant = load_plant(PLANT)
    loop = RobustLoop(ClosedLoop(plant, "none", "fca"), plant.disturbance("gust"))
    e1, e2 = np.array([1.0, 0.0]), np.array([0.0, 1.0])
    small = 0.01 * e1
    assert loop.cert.certifies(small) and not loop.cert.certifies(30 * e1)
    assert loop.run(small) == ("converged", 0) and loop.certified  # by the robust terminal set at x0
    out, steps = loop.run(30 * e1)  # inside the robust NCR (36), outside the certificate: simulated
    assert out == "converged" and steps > 0 and not loop.certified
    assert loop.run(0.5 * small)[0] == "converged" and not loop.certified  # the ray keeps its record
    assert loop.run(0.01 * e2)[0] == "converged" and loop.certified  # a new ray, a new record
    assert loop.run(40 * e2) == ("diverged", 0) and loop.certified  # outside the robust NCR: no change


def _rows(df):
    return df.drop(columns=[c for c in df.columns if c.endswith("_s")]).sort_values(
        ["fault", "controller", "ray"]).reset_index(drop=True)


def test_zero_disturbance_and_same_true_plant_give_todays_rows(tmp_path):
    """``--disturbance`` with the zero set, ``--true-plant`` equal to ``--plant``: the same rows, bit for bit.

    Also the knobs at their defaults written out (scale 0 of the gust, ``mismatch_A = mismatch_B = 1``,
    ``stuck_error = 0``).
    """
    base = _rows(run(tmp_path, "base"))
    zero = _rows(run(tmp_path, "zero", disturbances=("zero",)))
    same = _rows(run(tmp_path, "same", true_plant=PLANT))
    scaled = _rows(run(tmp_path, "scaled", disturbances=("gust",), disturbance_scale=0.0))
    knobs = _rows(run(tmp_path, "knobs", true_plant=PLANT, mismatch_A=1.0, mismatch_B=1.0, stuck_error=0.0))
    for other in (zero, same, scaled, knobs):
        assert list(other.columns) == list(base.columns)
        for c in base.columns:
            assert base[c].equals(other[c]), c


def test_robust_certificate_is_invariant_under_every_vertex_sequence():
    """States the certificate accepts stay inside X_free (on the law) under random vertex sequences."""
    plant = load_plant(PLANT)
    loop = RobustLoop(ClosedLoop(plant, "none", "fca"), plant.disturbance("gust"))
    cert = loop.cert
    assert isinstance(cert, RobustTerminalCertificate) and cert.ok
    rng = np.random.default_rng(0)
    dist = plant.disturbance("gust")
    X = np.array([x for x in rng.uniform(-3, 3, size=(300, 2)) if cert.certifies(x)])
    accepted = len(X)
    # three random vertex sequences of 300 steps from every accepted state, all states stepped at once
    Y = np.repeat(X, 3, axis=0)
    for _ in range(300):
        G = Y @ cert.Gx.T
        assert np.all(G <= cert.hi + 1e-12) and np.all(G >= cert.lo - 1e-12)
        W = np.where(rng.random((len(Y), dist.q)) < 0.5, dist.lo, dist.hi)
        Y = Y @ cert.A_cl.T + W @ dist.E.T
    assert accepted > 20


def test_robust_ncr_shrinks_by_the_worst_disturbance():
    """Per real anti-stable mode the interval shrinks by the disturbance's range / (a - 1)."""
    plant = load_plant(PLANT)
    nominal = ClosedLoop(plant, "stuck", "standard")
    robust = RobustLoop(nominal, plant.disturbance("gust"))
    for d, a, (gmin, gmax), w in ((np.array([1.0, 0.0]), 1.05, RANGES["stuck"][0], 0.2),
                                 (np.array([-1.0, 0.0]), 1.05, RANGES["stuck"][0], 0.2),
                                 (np.array([0.0, 1.0]), 1.1, RANGES["stuck"][1], 0.1)):
        assert robust.ncr.radius(d) == pytest.approx(truth(d, (a, a), [(gmin, gmax)] * 2, (w, w)), rel=1e-12)
        assert nominal.ncr.radius(d) == pytest.approx(truth(d, (a, a), [(gmin, gmax)] * 2, (0, 0)), rel=1e-12)


@pytest.mark.parametrize("kw, fragment", [
    ({"disturbances": ("nope",)}, "unknown disturbance of plant 'decoupled': 'nope'; valid: gust, zero"),
    ({"true_plant": "mimo2x5"}, "true_plant: 'mimo2x5' has n = 14, the design plant 'decoupled' 2"),
    ({"disturbances": ("gust", "gust")}, "disturbances: 'gust' is listed twice"),
])
def test_bad_robust_options_are_one_line(tmp_path, kw, fragment):
    """Unknown names, other dimensions: a one-line error naming the field."""
    with pytest.raises(DoaError) as exc:
        run(tmp_path, "bad", **kw)
    assert fragment in str(exc.value) and "\n" not in str(exc.value)


def test_a_constant_gust_holding_the_loop_off_the_origin_is_a_bounded_orbit():
    """ADMIRE, elevon stuck, the constant gust ``hi``: the loop settles on an equilibrium outside the region
    where its law holds (never the origin's neighbourhood); the continued run is classified ``bounded``."""
    plant = load_plant("admire")
    loop = RobustLoop(ClosedLoop(plant, "stuck", "fca"), plant.disturbance("gust"))
    ps, w = loop.base.plant_step, loop.dist.E @ loop.dist.hi
    x = 1.9 * np.array([0.47930037, 0.68555955, -0.16202191, -0.15976986, -0.4984995])

    def step(x):
        return ps.next(x, ps.clip(loop.ctl.step(x).u)) + w

    for _ in range(3000):
        x = step(x)
    cert = loop.cert
    assert np.abs(step(x) - x).max() <= 1e-12 * np.abs(x).max()  # a fixed point of the disturbed loop
    g = cert.Gx @ x
    assert np.any((g > cert.hi) | (g < cert.lo)) and not cert.certifies(x)  # outside X_free: not converging
    assert loop.run(x)[0] == "undecided"
    assert loop.classify(band=False)[0] == "bounded"
    assert loop.classify(band=False) == ("undecided", 0)  # the continuation is used once


def test_cli_zero_disturbance_and_same_true_plant_give_todays_rows(tmp_path):
    """Through ``doa estimate``: ``--disturbance zero`` and ``--true-plant`` = ``--plant``, the same rows."""
    import pandas as pd
    from typer.testing import CliRunner

    from doa.cli.app import app

    def cli(name, *extra):
        out = tmp_path / f"cli-{name}.parquet"
        res = CliRunner().invoke(app, ["estimate", "--plant", PLANT, "--rays", "grid:8", "--jobs", "1",
                                       "--no-figure", "--quiet", "--out", str(out), *extra])
        assert res.exit_code == 0, res.output
        return _rows(pd.read_parquet(out))

    base = cli("base")
    for other in (cli("zero", "--disturbance", "zero"), cli("same", "--true-plant", PLANT),
                  cli("scaled", "--disturbance", "gust", "--disturbance-scale", "0")):
        assert list(other.columns) == list(base.columns)
        for c in base.columns:
            assert base[c].equals(other[c]), c
