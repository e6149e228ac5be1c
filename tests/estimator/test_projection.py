"""True 2-D projections, the search: on the 6-D box plant the projection on (y1, y2) is a known rectangle."""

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
    assert s.projection_searches == (mem.source != "sampled").sum() == len(mem) - 8  # a sampled start: no run
    assert s.projection_sims == mem.n_sims.sum() > 0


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
                                 "--tol", "1e-2", "--projection", "4", "--out", str(out), "--no-figure",
                                 "--quiet"])  # tol 1e-2 as the job test below: the columns are checked here
    assert r.exit_code == 0, r.output
    assert out.with_name("b.projection.parquet").is_file()
    r = CliRunner().invoke(app, ["summarize", str(out), "--json"])
    assert r.exit_code == 0 and '"projection_area"' in r.output and '"projection_area_outer"' in r.output
    r = CliRunner().invoke(app, ["plot", str(out)])  # the table beside the file is drawn and summarised
    assert r.exit_code == 0 and "projection_area" in (tmp_path / "doa-b-summary.md").read_text()
    assert not (tmp_path / "doa-b-none.svg").exists()
    r = CliRunner().invoke(app, ["estimate", "--plant", BOX6, "--rays", "sphere:16", "--projection", "2",
                                 "--out", str(out)])
    assert r.exit_code == 2 and "--projection: got 2" in r.output


def test_job_keys_projection_and_svg(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "box.toml").write_text(Path(BOX6).read_text())
    job = ('[estimate]\nplant = "box.toml"\ncontrollers = ["fca"]\nrays = "sphere:16"\ntol = 1e-2\njobs = 1\n'
           'out = "res/j.parquet"\nprojection = 4\nprojection_evals = 2\nsvg = true\n')
    (tmp_path / "j.toml").write_text(job)
    r = CliRunner().invoke(app, ["run", "j.toml", "--quiet"])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "res" / "doa-j-none.svg").is_file() and (tmp_path / "res" / "doa-j-none.png").is_file()
    from doa.results.schema import read_results
    from doa.results.support import read_projection

    pts = read_projection(tmp_path / "res" / "j.parquet",
                          read_results(tmp_path / "res" / "j.parquet").attrs["config_hash"])
    assert pts.attrs["angles"] == 4 and pts.attrs["evals"] == 2
    assert (pts[pts.kind == "member"].groupby("angle").size() <= 3 + 2).all()  # 3 starts + the budget
    (tmp_path / "bad.toml").write_text(job.replace("projection_evals = 2", "projection_evals = 0"))
    r = CliRunner().invoke(app, ["run", "bad.toml"])
    assert r.exit_code == 2 and "projection_evals': got 0" in r.output
