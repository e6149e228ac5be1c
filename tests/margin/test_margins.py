"""Margins against independent truth.

The bisection against analytic thresholds, the x0 scale against the estimator's own ray search, a simulated
margin bracketing a real change of verdict, the fragile flag from real verdicts, bad input.
"""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from doa.core.errors import DoaError, FaultError, ResultsError
from doa.estimator.bisection import search_ray
from doa.loop.closedloop import CONVERGED, DIVERGED, ClosedLoop
from doa.margin.job import find_flip, read_margins, run_margins
from doa.margin.spec import MarginError, parse_margin_job
from doa.plant.model import load_plant
from doa.simulation.scenarios import classify, read_scenario, run_scenario

REPO = Path(__file__).resolve().parents[2]
X0_DEG = [5.0, 5.0, 20.0, 10.0, 5.0]  # the report's Example 1 start (jobs/example1-admire.toml)
TOL = 1e-2


def job(tmp_path, scans, **top):
    """Parse a margin job on ADMIRE from the report's x0 with the given scans."""
    table = {"name": "t", "plant": "admire", "x0_deg": X0_DEG, "controllers": ["fca", "standard"], "jobs": 1,
             "out": str(tmp_path / "m.parquet"), "scan": scans, **top}
    return parse_margin_job(table, tmp_path / "job.toml")


# ------------------------------------------------------------------------------------------ bisection


@pytest.mark.parametrize("seek, point, a, b", [("largest", 0.1, 0.0, 1.0), ("largest", 0.8, 0.0, 1.0),
                                               ("smallest", 0.9, 0.0, 1.0), ("smallest", 0.05, 0.0, 1.0)])
def test_find_flip_brackets_an_analytic_threshold(seek, point, a, b):
    """From a holding or a failing point, the bracket holds the known threshold and is tol wide."""
    t = 0.3  # holds below t (largest) or above t (smallest)

    def probe(v):
        return "ok" if (v <= t if seek == "largest" else v >= t) else "no"

    flip = find_flip(probe, lambda s: s == "ok", seek, a, b, point, 1e-4)
    assert flip.status == "ok"
    assert flip.lo <= t <= flip.hi and flip.hi - flip.lo <= 1e-4 * (b - a)
    assert probe(flip.threshold) == "ok" and flip.fail_verdict == "no"


def test_find_flip_open_and_empty_ranges():
    """Holding up to the range end, failing everywhere, and the first change of a non-monotone verdict."""
    beyond = find_flip(lambda v: "ok", lambda s: s == "ok", "largest", 0.0, 1.0, 0.5, 1e-3)
    assert (beyond.status, beyond.threshold, beyond.hi) == ("beyond_range", 1.0, np.inf)
    none = find_flip(lambda v: "no", lambda s: s == "ok", "smallest", 0.0, 1.0, 0.5, 1e-3)
    assert none.status == "fails_everywhere" and np.isnan(none.threshold)
    # a grid walk finds the first change from the point, even when the far end holds again
    probe = lambda v: "no" if 0.6 <= v <= 0.7 else "ok"  # noqa: E731
    flip = find_flip(probe, lambda s: s == "ok", "largest", 0.0, 1.0, 0.1, 1e-4, grid=20)
    assert flip.status == "ok" and abs(flip.hi - 0.6) <= 1e-4


# ------------------------------------------------------------------------------------------ certified


def test_x0_scale_is_the_estimators_r_lo_over_norm_x0_and_fragile_from_real_runs(tmp_path):
    """Fixed fault: threshold = r_lo / |x0| of search_ray along x0; verdicts = independent runs."""
    j = job(tmp_path, [{"name": "x0", "scalar": "x0_scale", "tol": TOL,
                        "conditions": [{"fault": "none"}, {"fault": "tighter"}]}])
    df = run_margins(j)
    plant = load_plant("admire")
    x0 = np.deg2rad(X0_DEG)
    d = x0 / np.linalg.norm(x0)
    for r in df.itertuples():
        loop = ClosedLoop(plant, r.condition, r.controller)
        ref = search_ray(loop, d, tol=TOL)  # the estimator's per-ray search, called directly
        assert r.status == ref.status == "ok"
        assert r.threshold == pytest.approx(ref.r_lo / np.linalg.norm(x0), rel=TOL)
        assert r.hi == pytest.approx(ref.r_hi / np.linalg.norm(x0), rel=TOL)
        runs = {s: loop.run(s * x0)[0] for s in (0.5, 1.0, 2.0)}  # real verdicts, outside the margin code
        assert (r.verdict_half, r.verdict_point, r.verdict_double) == (runs[0.5], runs[1.0], runs[2.0])
        assert r.fragile == (len(set(runs.values())) > 1)
    tight = df[df.condition == "tighter"].set_index("controller")
    # the reviewer's figures along x0 under `tighter`: FCA about 1.08, standard MPC about 1.28
    assert tight.threshold["fca"] == pytest.approx(1.08, abs=0.02)
    assert tight.threshold["standard"] == pytest.approx(1.28, abs=0.02)
    assert tight.fragile.all() and tight.verdict_double.eq(DIVERGED).all()
    assert not df[df.condition == "none"].fragile.any()
    assert df.attrs["kind"] == "margin" and (tmp_path / "m.parquet.runs" / "x0-direction.csv").is_file()


def test_stuck_position_margin_brackets_a_certified_change(tmp_path):
    """The stuck-position bracket: converged at lo, not at hi (independent certified runs)."""
    j = job(tmp_path, [{"name": "sp", "scalar": "stuck_position", "unit": "deg", "range": [-30.0, 30.0],
                        "point": -5.0, "seek": "largest", "tol": TOL, "controllers": ["fca"],
                        "conditions": [{"fault": "stuck"}]}])
    r = run_margins(j).iloc[0]
    from doa.plant.faultparams import apply_fault_params

    x0 = np.deg2rad(X0_DEG)
    outcome = {}
    for v in (r.lo, r.hi):
        plant = apply_fault_params(load_plant("admire"), {"stuck_position": np.deg2rad(v)}, ("stuck",))
        try:
            outcome[v] = ClosedLoop(plant, "stuck", "fca").run(x0)[0]
        except FaultError:  # near +16 deg the origin stops being admissible for the allocator
            outcome[v] = "infeasible"
    assert r.status == "ok" and r.decided_by == "certified" and r.hi - r.lo <= TOL * 60
    assert outcome[r.lo] == CONVERGED and outcome[r.hi] != CONVERGED and outcome[r.hi] == r.verdict_fail


def test_non_estimable_controller_is_recorded_not_run(tmp_path, monkeypatch):
    """A controller the estimator refuses gets a row with its status and the reason."""
    from doa.controllers import protocols

    class StepOnly:  # a controller with a step and nothing the estimator could certify or simulate
        name = "step-only"

        def __init__(self, plant, fault):
            self.m = plant.m

        def step(self, x, u_prev=None, ref=None):
            return protocols.Move(np.zeros(2), np.zeros(self.m), "solved")

    monkeypatch.setitem(protocols._REGISTRY, "step-only", StepOnly)
    j = job(tmp_path, [{"name": "x0", "scalar": "x0_scale", "tol": TOL, "controllers": ["step-only"],
                        "conditions": [{"fault": "none"}]}])
    r = run_margins(j).iloc[0]
    assert r.status == "not_estimable" and np.isnan(r.threshold) and "estimable" in r.note


# ------------------------------------------------------------------------------------------ simulated


def test_scenario_margin_brackets_a_flip_and_agrees_with_the_certificate(tmp_path):
    """Scenario x0 scale: the segment is stable at lo, not at hi; it matches the certified ray."""
    scan = {"name": "sc", "scalar": "x0_scale", "scenario": str(REPO / "jobs/example1-admire.toml"),
            "segment": "tighter range", "methods": ["fca"], "range": [0.5, 2.0], "point": 1.0, "tol": TOL}
    r = run_margins(job(tmp_path, [scan])).iloc[0]
    assert r.decided_by == "simulated" and r.status == "ok" and r.hi - r.lo <= TOL * 1.5
    sc = read_scenario(REPO / "jobs/example1-admire.toml")
    sc = dataclasses.replace(sc, methods=tuple(m for m in sc.methods if m.key == "fca"))
    seg = next(g for g in sc.segments if g.name == "tighter range")
    verdicts = []
    for s in (r.lo, r.hi):  # simulate at both ends, independently of the margin code
        rec = run_scenario(dataclasses.replace(sc, x0=s * sc.x0))
        a, b = sc.sample(seg.from_s), sc.sample(seg.to_s)
        part = rec[(rec.t >= a) & (rec.t < b)]
        final = rec.final_status.iloc[0]
        stopped = final if final != "solved" and rec.t.max() < b else None
        verdicts.append(classify(part, sc.plant, len(part) > 0, stopped))
    assert verdicts[0] == "stable" and verdicts[1] != "stable"
    # the tighter segment restarts from x0 at 30 s under the tighter limits: the estimator's ray of x0
    plant = load_plant("admire")
    x0 = np.deg2rad(X0_DEG)
    ref = search_ray(ClosedLoop(plant, "tighter", "fca"), x0 / np.linalg.norm(x0), tol=TOL)
    assert r.lo <= ref.r_hi / np.linalg.norm(x0) and ref.r_lo / np.linalg.norm(x0) <= r.hi


# ------------------------------------------------------------------------------------------ files and CLI


def test_margin_job_through_doa_run_and_margin_command(tmp_path):
    """``doa run`` dispatches [margin]; ``doa margin`` gives the same rows."""
    from doa.cli.app import app

    out = tmp_path / "r.parquet"
    text = (REPO / "jobs/margin-example1.toml").read_text()
    data = tomllib.loads(text)
    scan = data["margin"]["scan"][0]
    assert scan["scalar"] == "x0_scale" and len(scan["conditions"]) >= 6 and scan["rays"] == "sphere:16"
    p = tmp_path / "small.toml"
    p.write_text(f'[margin]\nname = "s"\nplant = "admire"\nx0_deg = {X0_DEG}\ncontrollers = ["fca"]\n'
                 f'jobs = 1\n[[margin.scan]]\nname = "x0"\nscalar = "x0_scale"\ntol = {TOL}\n'
                 'rays = "grid:4"\n'
                 'conditions = [{ fault = "tighter" }]\n')
    res = CliRunner().invoke(app, ["run", str(p), "--out", str(out), "--quiet"])
    assert res.exit_code == 0, res.output
    df = read_margins(out)
    assert list(df.direction) == ["x0", *(f"grid:4#{i} θ={90 * i}°" for i in range(4))]
    assert (tmp_path / "r-x0.png").is_file()
    res = CliRunner().invoke(app, ["margin", str(p), "--out", str(tmp_path / "r2.parquet"), "--quiet"])
    assert res.exit_code == 0, res.output
    assert read_margins(tmp_path / "r2.parquet").threshold.tolist() == pytest.approx(df.threshold.tolist())
    with pytest.raises(ResultsError, match="not a margin results file"):
        read_margins(next((tmp_path / "r.parquet.runs").glob("*-x0.parquet")))


@pytest.mark.parametrize("scan, message", [
    ({"scalar": "speed", "conditions": [{"fault": "none"}]}, "field 'margin.scan[0].scalar': got 'speed'"),
    ({"scalar": "stuck_position", "range": [1.0, 1.0], "point": 1.0, "conditions": [{"fault": "stuck"}]},
     "field 'margin.scan[0].range': got [1.0, 1.0], expected two finite numbers [lo, hi] with lo < hi"),
    ({"scalar": "limit_scale", "range": [0.5, 1.0], "point": 2.0, "conditions": [{"fault": "tighter"}]},
     "field 'margin.scan[0].point': got 2.0, expected a value in the range [0.5, 1.0]"),
    ({"scalar": "event_time", "range": [0.0, 1.0], "point": 0.5, "conditions": [{"fault": "none"}]},
     "got 'event_time' without a scenario"),
    ({"scalar": "x0_scale", "conditions": []},
     "field 'margin.scan[0].conditions': got [], expected at least one"),
    ({"scalar": "x0_scale", "conditions": [{"fault": "broken"}]},
     "unknown fault of plant 'admire': 'broken'"),
    ({"scalar": "x0_scale", "seek": "middle", "conditions": [{"fault": "none"}]},
     "field 'margin.scan[0].seek'"),
])
def test_bad_input_is_one_line(tmp_path, scan, message):
    """Unknown scalar, empty range, point outside, ... : one line naming the field and the value."""
    with pytest.raises(DoaError) as err:
        job(tmp_path, [{"name": "bad", **scan}])
    assert message in str(err.value) and "\n" not in str(err.value)


def test_bad_job_through_the_cli_is_exit_2(tmp_path):
    """A bad margin job through ``doa run``: ``doa: error: ...``, exit code 2, no traceback."""
    from doa.cli.app import app

    p = tmp_path / "bad.toml"
    p.write_text('[margin]\nname = "b"\nplant = "admire"\nx0 = [1.0, 0.0]\n[[margin.scan]]\nname = "x"\n'
                 'scalar = "x0_scale"\nconditions = [{ fault = "none" }]\n')
    res = CliRunner().invoke(app, ["run", str(p)])
    assert res.exit_code == 2 and res.output.startswith("doa: error: ") and "margin.x0" in res.output
    assert len(res.output.strip().splitlines()) == 1
    assert MarginError.__mro__[1].__name__ == "JobError"
