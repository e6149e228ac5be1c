"""True 2-D projections, the search: on the 6-D box plant the projection onto (y1, y2) is a known rectangle."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from doa.cli.app import app
from doa.estimator.batch import EstimateConfig, estimate
from doa.estimator.config import resolve
from doa.estimator.projection import project
from doa.results.support import member, projection_summary

BOX6 = str(Path(__file__).resolve().parents[1] / "plants" / "box6-box.toml")
LAM = np.array([1.05, 1.1, 1.15, 1.2, 1.25, 1.3])
HALF = 1 / (LAM - 1)  # the domain is the box |x_i| < HALF_i (and so is the NCR)
TRUTH = 4 * HALF[0] * HALF[1]  # area of the projection onto (y1, y2) = (x1, x2)


@pytest.fixture(scope="module")
def box(tmp_path_factory):
    cfg = EstimateConfig(plant=BOX6, controllers=("fca",), rays="sphere:32", tol=1e-3, jobs=1,
                         out=str(tmp_path_factory.mktemp("box") / "box.parquet"))
    return cfg, estimate(cfg)


def _inside_box(pts):
    d = pts[[f"d_{i}" for i in range(6)]].to_numpy()
    x = d * pts.r_lo.to_numpy()[:, None]
    return np.all(np.abs(x) <= HALF * (1 + 1e-9), axis=1)


def test_projection_area_of_the_box_is_within_3_percent_and_the_outer_bound_holds(box):
    cfg, df = box
    pts = project(resolve(cfg), df, angles=8)
    s = projection_summary(pts, df).iloc[0]
    assert 0.97 * TRUTH <= s.projection_area <= TRUTH  # certified points: never outside the rectangle
    assert TRUTH <= s.projection_area_outer <= TRUTH * (1 + 1e-6)
    mem = pts[pts.kind == "member"]
    ok = member(mem.decided_by, mem.r_lo)
    assert ok.all() and _inside_box(mem).all()  # every point a certified member, inside the true domain
    assert (pts.kind == "ncr_vertex").sum() == 4
    assert s.projection_unconverged == 0  # from the NCR corner no move improves: every search settles
    assert s.projection_searches == len(mem) and s.projection_sims == mem.n_sims.sum() > 0


def test_the_compass_search_alone_finds_the_corners(box):
    cfg, df = box
    # no sampled rays, no NCR maximiser: the minimum-norm direction C2⁺ w starts on an edge midpoint
    pts = project(resolve(cfg), None, angles=8, starts=("min_norm",))
    s = projection_summary(pts).iloc[0]
    assert s.projection_area >= 0.97 * TRUTH
    start = projection_summary(pts[pts.source == "min_norm"]).iloc[0]
    assert start.projection_area < 0.97 * TRUTH  # the starts alone fall short: the search did the work
    per_angle = pts[pts.kind == "member"].groupby("angle").size()
    assert (per_angle <= 1 + 4 * 6).all()  # the budget: starts + 4 n searches per direction
    short = projection_summary(project(resolve(cfg), None, angles=8, evals=3, starts=("min_norm",))).iloc[0]
    assert short.projection_unconverged == 8 and short.projection_area < s.projection_area  # cut short: said


def test_summarize_json_carries_the_projection(box, tmp_path):
    cfg, df = box
    out = tmp_path / "b.parquet"
    r = CliRunner().invoke(app, ["estimate", "--plant", BOX6, "--controller", "fca", "--rays", "sphere:16",
                                 "--projection", "4", "--out", str(out), "--no-figure", "--quiet"])
    assert r.exit_code == 0, r.output
    assert out.with_name("b.projection.parquet").is_file()
    r = CliRunner().invoke(app, ["summarize", str(out), "--json"])
    assert r.exit_code == 0 and '"projection_area"' in r.output and '"projection_area_outer"' in r.output
    r = CliRunner().invoke(app, ["estimate", "--plant", BOX6, "--rays", "sphere:16", "--projection", "2",
                                 "--out", str(out)])
    assert r.exit_code == 2 and "--projection: got 2" in r.output
