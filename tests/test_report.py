"""``doa report``: the assumptions table, the volume ratios (theory: P ⊆ AMS), the claims logic, end to end."""

import re

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

import doa.report as report
from doa.cli import app

from .conftest import REPO


def test_assumptions_table_is_the_readmes():
    tab = report.assumptions_table()
    lines = tab.strip().splitlines()
    assert lines[0].startswith("| where | choice | why |")
    assert any("ADMIRE" in ln for ln in lines) and all(ln.startswith("|") for ln in lines)


def test_volume_ratios_are_inside_zero_one():
    vr = report.volume_ratios()
    ok = vr.dropna(subset=["ratio"])
    assert {"admire", "mimo2x5", "planar_robot"} <= set(ok.plant)
    assert np.all((ok.ratio > 0) & (ok.ratio <= 1 + 1e-9))  # the feasible region lies in the attainable set


def _seg(rows):
    return pd.DataFrame([dict(key=k, J_s=j, stability=s, max_v_discrepancy=dv, median_us=us)
                         for k, j, s, dv, us in rows])


def test_claims_follow_the_measurements():
    t = {"1": _seg([("standard", 1.0, "stable", 0, 10), ("fca", 1.01, "stable", 0, 9), ("qp", 1.0, "stable", 0.1, 50)]),
         "2": _seg([("standard", 2.0, "stable", 0, 10), ("fca", 2.1, "stable", 0, 9), ("qp", 9.0, "unstable", 1, 50)]),
         "3": _seg([("standard", 3.0, "stable", 0, 10), ("fca", 3.1, "stable", 0, 9), ("qp", 5.0, "stable", 1, 50)])}
    e2 = _seg([("dqp-eq32", 2.0, "bounded", 0.1, 1), ("dfca-eq32", 1.0, "bounded", 0, 1),
               ("dfca-eq33", 3.0, "stable", 0, 1), ("dqp-eq33", 9.0, "unstable", 2, 1)])
    doa = pd.DataFrame({"fault": ["none", "none", "stuck", "stuck"], "controller": ["fca", "standard"] * 2,
                        "area": [2.0, 1.0, 1.0, 0.8], "area_common": [2.0, 1.0, 1.0, 0.8],
                        "area_fca_over_standard": [2.0, np.nan, 1.25, np.nan]})
    by = {c.claim: c for c in report.claims(t, e2, e2, doa)}
    find = lambda s: next(c for k, c in by.items() if s in k)  # noqa: E731
    assert find("unstable in the tighter").reproduced == "yes"
    assert find("unstable in the stuck").reproduced == "no"
    assert find("same performance").reproduced == "yes"
    assert find("enlarges the domain").reproduced == "yes" and "none 2" in find("enlarges the domain").measured
    assert find("dynamic FCA-MPC maintains stability").reproduced == "yes"
    assert find("less computation time").reproduced == "yes"
    doa.loc[doa.fault == "stuck", "area_fca_over_standard"] = 0.5
    assert {c.claim: c for c in report.claims(t, e2, e2, doa)}[find("enlarges").claim].reproduced == "partly"


def _shorten(src, dst, duration, subs=()):
    text = src.read_text().replace("duration_s = 75.0", f"duration_s = {duration}").replace(
        "duration_s = 60.0", f"duration_s = {duration}")
    for a, b in subs:
        text = text.replace(a, b)
    dst.write_text(text)
    return dst


def test_report_end_to_end_on_short_runs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    ex1 = [("t_s = 25.0", "t_s = 1.0"), ("t_s = 30.0", "t_s = 1.5"), ("t_s = 50.0", "t_s = 2.0"),
           ("t_s = 60.0", "t_s = 2.5"), ("from_s = 25.0", "from_s = 1.0"), ("to_s = 25.0", "to_s = 1.0"),
           ("from_s = 50.0", "from_s = 2.0"), ("to_s = 50.0", "to_s = 2.0"), ("to_s = 75.0", "to_s = 3.0")]
    ex2 = [("to_s = 60.0", "to_s = 3.0")]
    jobs = (_shorten(REPO / "jobs" / "example1-admire.toml", tmp_path / "e1.toml", 3.0, ex1),
            _shorten(REPO / "jobs" / "example2-robot.toml", tmp_path / "e2.toml", 3.0, ex2),
            _shorten(REPO / "jobs" / "example2-robot-slow.toml", tmp_path / "e3.toml", 3.0, ex2),
            _shorten(REPO / "jobs" / "example1-admire-stuck5.toml", tmp_path / "e4.toml", 3.0, ex1))
    monkeypatch.setattr(report, "SCENARIO_JOBS", tuple(str(j) for j in jobs))
    monkeypatch.setattr(report, "DOA_JOB", str(REPO / "jobs" / "smoke.toml"))
    sweep = (REPO / "jobs" / "horizon-sweep.toml").read_text()
    sweep = sweep.replace('rays = "grid:32"', 'rays = "grid:4"').replace('tol = 1e-3', 'tol = 1e-2')
    sweep = sweep.replace('faults = ["none", "tighter", "stuck"]', 'faults = ["stuck"]')
    sweep = sweep.replace("N = [3, 5, 8, 10, 15, 20]", "N = [5, 10]")
    (tmp_path / "sweep.toml").write_text(sweep)
    monkeypatch.setattr(report, "SWEEP_JOBS", (str(tmp_path / "sweep.toml"),))
    res = CliRunner().invoke(app, ["report", "--out", str(tmp_path / "rep" / "REPORT.md")])
    assert res.exit_code == 0, res.output
    text = (tmp_path / "rep" / "REPORT.md").read_text()
    for needle in ("Table 1", "Table 2", "Table 3", "## Claims", "stuck at −5°", "rays bounded under every fault", "horizon and stuck-position sweeps", "Fig. 9", "Fig. 10", "Fig. 12",
                   "vol(P)/vol(AMS)", "| where | choice | why |"):
        assert needle in text, needle
    for img in re.findall(r"!\[[^]]*\]\(([^)]+)\)", text):
        assert (tmp_path / "rep" / img).is_file(), img
    assert str(tmp_path) not in text  # no machine-specific paths
    # every markdown table row of the claims section has the five columns
    claims = text.split("## Claims")[1].split("\n## ")[0]
    rows = [ln for ln in claims.splitlines() if ln.startswith("|")]
    assert len(rows) > 10 and all(ln.count("|") == 6 for ln in rows)


@pytest.mark.parametrize("cmd", ["report"])
def test_report_help(cmd):
    assert CliRunner().invoke(app, [cmd, "--help"]).exit_code == 0
