"""Dynamic FCA and dynamic QP (laws depending on u(t-1)) estimated by simulation, checked independently.

Ray: the direction of Example 1's x0 (alpha 5 deg, beta 5 deg, p 20 deg/s, q 10 deg/s, r 5 deg/s) on ADMIRE
with the tightened limits and the plant's rate limits (eq. 9) applied.  The bracket is checked against
``doa.simulation.runs.simulate`` (the scenario simulator: its own loop, clip to eq. 9, 3000 samples): the run
from ``r_lo d`` reaches the origin, the run from just past ``r_hi d`` does not.
"""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from doa.cli.app import app
from doa.estimator.bisection import search_ray
from doa.loop.closedloop import ClosedLoop
from doa.plant.model import load_plant
from doa.simulation.runs import SimulationSpec, simulate

X0 = np.deg2rad([5.0, 5.0, 20.0, 10.0, 5.0])
D = X0 / np.linalg.norm(X0)


def _final(plant, controller, params, x0, steps=3000):
    rec = simulate(SimulationSpec(plant, controller, "tighter", x0, steps, params=params, enforce_rates=True))
    x = np.array(rec.attrs["x_final"])
    return rec.attrs["final_status"], float(np.abs(x).max())


# the dynamic-qp case runs in the slow set: the dynamic-fca case checks the same simulation-only bracket
@pytest.mark.parametrize("controller, params", [("dynamic-fca", {}), pytest.param(
    "unconstrained", {"allocator": "dynamic-qp"}, marks=pytest.mark.slow, id="unconstrained-params1")])
def test_dynamic_scheme_bracket_matches_an_independent_simulation(controller, params):
    plant = load_plant("admire")
    loop = ClosedLoop(plant, "tighter", controller, params, rates=True)
    res = search_ray(loop, D, tol=2e-2)
    assert res.status == "ok_simulated" and 0 < res.r_lo < res.r_hi <= res.r_ncr
    # the divergence bound is the true attainable set's: the same as standard MPC's, whatever the scheme
    std = ClosedLoop(plant, "tighter", "standard", rates=True)
    assert res.r_ncr == pytest.approx(std.ncr.radius(D), rel=1e-12)
    status, xmax = _final(plant, controller, params, res.r_lo * D)
    assert status == "solved" and xmax < 1e-6 * res.r_lo
    status, xmax = _final(plant, controller, params, 1.02 * res.r_hi * D)
    assert status != "solved" or xmax > 1e-3 * res.r_hi  # not at the origin after 3000 samples


# fast counterpart: test_dynamic_scheme_bracket_matches_an_independent_simulation[dynamic-fca-params0]
@pytest.mark.slow
def test_doa_estimate_of_dynamic_fca_with_rates(tmp_path):
    res = CliRunner().invoke(app, ["estimate", "--plant", "admire", "--fault", "tighter", "--controller",
                                   "dynamic-fca", "--rates", "--rays", "grid:2", "--tol", "0.05",
                                   "--jobs", "1",
                                   "--out", str(tmp_path / "d.parquet"), "--no-figure", "--json"])
    assert res.exit_code == 0, res.output
    import pandas as pd

    df = pd.read_parquet(tmp_path / "d.parquet")
    assert set(df.status) == {"ok_simulated"} and (df.r_lo > 0).all() and (df.r_lo <= df.r_ncr).all()
