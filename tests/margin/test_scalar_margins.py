"""Margins on the scalar plant ``x+ = 1.5 x + v``, ``|v| <= 3 s`` (``s`` the limit scale), whose domain of
attraction is known in closed form: ``|x| < 3 s / (1.5 - 1) = 6 s`` (an aggressive MPC reaches it).

From ``x0 = 2`` the x0 scale holds up to 3 (the estimator along x0, :mod:`doa.margin.estimate`), and the
limit scale holds down to 1/3 (certified probes, :mod:`doa.margin.probes`); the rows round-trip through the
declared schema (:mod:`doa.margin.table`) and are drawn (:mod:`doa.margin.figures`).
"""

from __future__ import annotations

import numpy as np
import pytest

from doa.core.errors import ResultsError
from doa.margin.estimate import controller_status, slug
from doa.margin.figures import finding, write_margin_figures
from doa.margin.job import run_margins
from doa.margin.probes import CertifiedProbe
from doa.margin.spec import parse_margin_job
from doa.margin.table import MARGIN_SCHEMA, read_margins, row_template

TOL = 1e-3


@pytest.fixture
def scalar_job(tmp_path, scalar_plant_file):
    plant = scalar_plant_file(lam=1.5, N=5, Q=1000.0)
    table = {"name": "scalar", "plant": str(plant), "x0": [2.0], "controllers": ["fca", "standard"],
             "jobs": 1,
             "out": str(tmp_path / "m.parquet"),
             "scan": [{"name": "x0", "scalar": "x0_scale", "tol": TOL, "conditions": [{"fault": "none"}]},
                      {"name": "limits", "scalar": "limit_scale", "seek": "smallest", "range": [0.1, 2.0],
                       "point": 1.0, "tol": TOL, "controllers": ["fca"], "conditions": [{"fault": "none"}]}]}
    return parse_margin_job(table, tmp_path / "job.toml")


def test_scalar_margins_match_the_closed_form(scalar_job, tmp_path):
    df = run_margins(scalar_job)
    x0 = df[df.margin == "x0"].set_index("controller")
    for c in ("fca", "standard"):
        assert x0.status[c] == "ok" and x0.lo[c] <= 3.0 <= x0.hi[c] * (1 + 1e-9)
        assert x0.threshold[c] >= 3.0 * (1 - 2e-3)  # within the tolerance of the exact 6 / |x0|
        # x = 1, 2 and 4 all lie inside |x| < 6: no verdict flips within a factor 2 of the point
        assert (x0.verdict_half[c], x0.verdict_point[c], x0.verdict_double[c]) == ("converged",) * 3
        assert not x0.fragile[c]
    lim = df[df.margin == "limits"].iloc[0]
    assert lim.status == "ok" and lim.decided_by == "certified"
    assert 1 / 3 <= lim.threshold <= 1 / 3 * (1 + 2e-3) + TOL * 1.9  # holds only where 2 < 6 s
    assert lim.verdict_fail == "diverged"
    back = read_margins(df.attrs["path"])
    assert list(back.columns) == MARGIN_SCHEMA.names and len(back) == len(df)
    assert back.attrs["config"]["name"] == "scalar"


def test_margin_figures_and_finding(scalar_job, tmp_path):
    df = run_margins(scalar_job)
    text = finding(df[df.margin == "x0"])
    assert "tie" in text or "widest margin" in text  # both reach the same exact margin 3
    paths = write_margin_figures(df, tmp_path / "fig", "m", {"x0": "x0 scale", "limits": "limit scale"})
    assert {p.suffix for p in paths} >= {".png"} and all(p.is_file() for p in paths)


def test_probe_and_status_against_direct_reasoning(scalar_job):
    scan = scalar_job.scans[1]
    cond = scan.conditions[0]
    probe = CertifiedProbe(scalar_job, scan, cond, "fca")
    assert probe(0.25) == "diverged"  # 2 > 6 * 0.25: no admissible v brings it back
    assert probe(0.5) == "converged"  # 2 < 3
    assert probe.holds("converged") and not probe.holds("diverged") and len(probe.cache) == 2
    assert controller_status(scalar_job, cond, "fca") == ("ok", None)
    assert controller_status(scalar_job, cond, "dynamic-fca")[0] == "not_estimable"
    assert slug("none × 0.5 (act. 2)") == "none-0.5-act.-2"
    row = row_template(scan, "scalar", cond.label, "fca", "fca", "smallest")
    assert set(row) == set(MARGIN_SCHEMA.names) and np.isnan(row["threshold"])


def test_reading_something_else_as_margins_is_refused(tmp_path, scalar_plant_file):
    from doa import EstimateConfig, estimate

    dirs = tmp_path / "d.csv"
    dirs.write_text("1\n")
    df = estimate(EstimateConfig(plant=str(scalar_plant_file()), faults=("none",), controllers=("fca",),
                                 rays="file", directions=str(dirs), jobs=1, out=str(tmp_path / "e.parquet")))
    with pytest.raises(ResultsError, match="not a margin results file"):
        read_margins(df.attrs["path"])
