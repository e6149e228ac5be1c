"""``doa report``: the assumptions table, the volume ratios (P ⊆ AMS), the claims logic, end to end."""

import re

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

import doa.report.build as report
from doa.cli.app import app

from ..conftest import REPO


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
    return pd.DataFrame(
        [
            dict(key=k, J_s=j, J_s_partial=np.nan, stability=s, max_v_discrepancy=dv, median_us=us)
            for k, j, s, dv, us in rows
        ]
    )


def _ex1(qp_tighter="stable", fca_js=1.01):
    return {
        "1": _seg(
            [
                ("standard", 1.0, "stable", 0, 10),
                ("fca", fca_js, "stable", 0, 9),
                ("qp", 1.0, "stable", 0.1, 50),
            ]
        ),
        "2": _seg(
            [("standard", 2.0, "stable", 0, 10), ("fca", 2.1, "stable", 0, 9), ("qp", 9.0, qp_tighter, 1, 50)]
        ),
        "3": _seg(
            [("standard", 3.0, "stable", 0, 10), ("fca", 3.1, "stable", 0, 9), ("qp", 3.0, "stable", 1, 50)]
        ),
    }


def _e2(dfca33="stable"):
    return _seg(
        [
            ("dqp-eq32", 2.0, "bounded", 0.1, 1),
            ("dfca-eq32", 1.0, "bounded", 0, 1),
            ("dfca-eq33", 1.2, dfca33, 0, 1),
            ("dqp-eq33", 9.0, "unstable", 2, 1),
        ]
    )


def _evidence(ex1_double=None):
    from doa.report.claims import Evidence

    margins = pd.DataFrame(columns=["margin", "direction", "method", "condition", "seek"])
    return Evidence(
        ex1={0.5: _ex1(), 1.0: _ex1(), 2.0: ex1_double or _ex1()},
        ex2={10.0: _e2(), 20.0: _e2(), 40.0: _e2()},
        margins=margins,
    )


def test_claims_follow_the_measurements_and_their_factor2_neighbours():
    from doa.report.claims_table import claims, summary

    rows = claims(_evidence())
    by = {c.claim: c for c in rows}
    find = lambda s: next(c for k, c in by.items() if s in k)  # noqa: E731
    assert find("unstable in the tighter").verdict == "no"
    assert find("same performance").verdict == "yes" and find("same performance").fragile is False
    assert find("dynamic FCA-MPC maintains stability").verdict == "yes"
    assert find("less computation time").verdict == "yes"
    assert all(c.margin for c in rows)  # every row has a margin (here: what was measured, or "not measured")
    # the same claim is fragile when its verdict differs at x0 x2
    rows2 = claims(_evidence(ex1_double=_ex1(fca_js=1.5)))
    c2 = next(c for c in rows2 if "same performance" in c.claim)
    assert c2.verdict == "yes" and c2.fragile is True and "x0 ×2: no" in c2.margin
    text = summary(rows2)
    n_yes = sum(c.verdict == "yes" for c in rows2)
    assert f"{len(rows2)} claims" in text and f"{n_yes} hold at the paper's point" in text
    assert f"C{rows2.index(c2) + 1}" in text.split("fragile")[1]


def test_margin_text_reads_the_rows():
    from doa.report.claims import interval_text, range_text

    r = pd.Series(
        {
            "scalar": "x0_scale",
            "unit": "× x0",
            "status": "ok",
            "seek": "largest",
            "threshold": 1.079,
            "lo": 1.079,
            "hi": 1.08,
        }
    )
    assert range_text(r) == "x0 × ≤ 1.08"
    s = r.copy()
    s.update({"scalar": "stuck_position", "unit": "deg", "seek": "smallest", "threshold": -28.5})
    big = s.copy()
    big.update({"seek": "largest", "threshold": 16.0})
    assert interval_text((big, s)) == "stuck at -28.5 … 16 deg"
    f = r.copy()
    f.update({"status": "fails_everywhere", "threshold": np.nan, "lo": 0.0625, "hi": 16.0})
    assert range_text(f) == "nowhere in x0 × 0.0625 … 16"


def _shorten(src, dst, duration, subs=()):
    text = (
        src.read_text()
        .replace("duration_s = 75.0", f"duration_s = {duration}")
        .replace("duration_s = 60.0", f"duration_s = {duration}")
        .replace('"../results/', '"results/')
    )
    for a, b in subs:
        text = text.replace(a, b)
    dst.write_text(text)
    return dst


# fast counterpart: test_claims_follow_the_measurements_and_their_factor2_neighbours,
# test_margin_text_reads_the_rows, tests/report/test_report_parts.py, tests/report/test_report_knowledge.py
@pytest.mark.slow
def test_report_end_to_end_on_short_runs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    from ..conftest import EXAMPLE1_IN_3S

    ex1 = EXAMPLE1_IN_3S
    ex2 = [("to_s = 60.0", "to_s = 3.0")]
    jobs = (
        _shorten(REPO / "jobs" / "example1-admire.toml", tmp_path / "e1.toml", 3.0, ex1),
        _shorten(REPO / "jobs" / "example2-robot.toml", tmp_path / "e2.toml", 3.0, ex2),
        _shorten(REPO / "jobs" / "example2-robot-slow.toml", tmp_path / "e3.toml", 3.0, ex2),
        _shorten(REPO / "jobs" / "example1-admire-stuck5.toml", tmp_path / "e4.toml", 3.0, ex1),
    )
    monkeypatch.setattr(report, "SCENARIO_JOBS", tuple(str(j) for j in jobs))
    (tmp_path / "smoke.toml").write_text((REPO / "jobs" / "smoke.toml").read_text().replace('"../results/',
                                                                                            '"results/'))
    monkeypatch.setattr(report, "DOA_JOB", str(tmp_path / "smoke.toml"))
    sweep = (REPO / "jobs" / "horizon-sweep.toml").read_text()
    sweep = sweep.replace('"../results/', '"results/')
    sweep = sweep.replace('rays = "grid:32"', 'rays = "grid:4"').replace("tol = 1e-3", "tol = 1e-2")
    sweep = sweep.replace('faults = ["none", "tighter", "stuck"]', 'faults = ["stuck"]')
    sweep = sweep.replace("N = [3, 5, 8, 10, 15, 20]", "N = [5, 10]")
    (tmp_path / "sweep.toml").write_text(sweep)
    monkeypatch.setattr(report, "SWEEP_JOBS", (str(tmp_path / "sweep.toml"),))
    delay = (REPO / "jobs" / "delay-sweep.toml").read_text().replace('"../results/', '"results/')
    delay = delay.replace('rays = "grid:32"', 'rays = "grid:4"').replace("tol = 1e-3", "tol = 1e-2")
    delay = delay.replace("detection_delay = [0, 1, 2, 5, 10, 20]", "detection_delay = [0, 5]")
    (tmp_path / "delay-sweep.toml").write_text(delay)
    monkeypatch.setattr(report, "KNOWLEDGE_JOBS", {"delay-sweep": str(tmp_path / "delay-sweep.toml")})
    robust = (REPO / "jobs" / "robustness-mimo2x5.toml").read_text().replace('"../results/', '"results/')
    robust = robust.replace('rays = "sphere:8"', 'rays = "sphere:2"')
    robust = robust.replace('controllers = ["fca", "standard", "fca-terminal", "standard-terminal"]',
                            'controllers = ["fca", "fca-terminal"]')
    robust = robust.split("points = [")[0] + (
        'points = [{ disturbance_scale = 0.0, mismatch_A = 1.0, mismatch_B = 1.0 },'
        ' { disturbance_scale = 1.0, mismatch_A = 1.0, mismatch_B = 1.0 }]\n')
    (tmp_path / "robustness-mimo2x5.toml").write_text(robust)
    monkeypatch.setattr(report, "ROBUSTNESS_JOBS",
                        {"robustness-mimo2x5": str(tmp_path / "robustness-mimo2x5.toml")})
    figs = {}
    for key, job in report.FIG_JOBS.items():
        t = (REPO / job).read_text().replace('rays = "grid:64"', 'rays = "grid:4"').replace('"../results/',
                                                                                            '"results/')
        t = t.replace('rays = "sphere:64"', 'rays = "sphere:4"').replace("tol = 1e-3", "tol = 1e-2")
        t = (t.replace("projection = 8", "projection = 3")
             .replace("projection_evals = 16", "projection_evals = 1"))
        (tmp_path / f"{key}.toml").write_text(t)
        figs[key] = str(tmp_path / f"{key}.toml")
    monkeypatch.setattr(report, "FIG_JOBS", figs)
    (tmp_path / "m1.toml").write_text(
        '[margin]\nname = "m1"\nplant = "admire"\nx0_deg = [5.0, 5.0, 20.0, 10.0, 5.0]\n'
        'controllers = ["fca", "standard"]\ntol = 1e-1\nout = "results/m1.parquet"\n'
        '[[margin.scan]]\nname = "x0-scale"\nscalar = "x0_scale"\npoint = 1.0\n'
        'conditions = [{ fault = "none", label = "fault-free" }]\n'
    )
    (tmp_path / "m2.toml").write_text(
        f'[margin]\nname = "m2"\nout = "results/m2.parquet"\n[[margin.scan]]\nname = "x0-scale-per-segment"\n'
        f'scalar = "x0_scale"\nscenario = "{jobs[0]}"\nsegment = "tighter range"\nrange = [0.25, 4.0]\n'
        f"point = 1.0\ntol = 0.1\n"
    )
    (tmp_path / "m3.toml").write_text(
        f'[margin]\nname = "m3"\nout = "results/m3.parquet"\n[[margin.scan]]\nname = "ref-period"\n'
        f'scalar = "ref_period"\nscenario = "{jobs[1]}"\naccept = ["stable", "bounded"]\n'
        f'range = [2.0, 200.0]\n'
        f'point = 20.0\nseek = "smallest"\ntol = 0.1\n'
    )
    monkeypatch.setattr(report, "MARGIN_JOBS", tuple(str(tmp_path / f"m{i}.toml") for i in (1, 2, 3)))
    import doa.report.domain as rd

    monkeypatch.setattr(rd, "VALIDATION", {**rd.VALIDATION, "faults": ("stuck",), "rays": 2, "radii": 5})
    res = CliRunner().invoke(app, ["report", "--out", str(tmp_path / "rep" / "REPORT.md")])
    assert res.exit_code == 0, res.output
    text = (tmp_path / "rep" / "REPORT.md").read_text()
    for needle in (
        "Table 1",
        "Table 2",
        "Table 3",
        "## Claims",
        "stuck at −5°",
        "exact scaling by 1/2",
        "no capped ray",
        "horizon and stuck-position sweeps",
        "Fig. 9",
        "Fig. 10",
        "Fig. 11",
        "vol(P)/vol(AMS)",
        "| where | choice | why |",
        "Non-interval rays",
        "margin (stable while)",
        "**Summary.** Of the paper's",
        "late or wrong fault information",
        "robust domains (disturbance, model mismatch, terminal ingredients)",
        "### mimo2x5",
    ):
        assert needle in text, needle
    for img in re.findall(r"!\[[^]]*\]\(([^)]+)\)", text):
        assert (tmp_path / "rep" / img).is_file(), img
    assert str(tmp_path) not in text  # no machine-specific paths
    # every row of the claims table has its eight columns and a margin
    claims = text.split("## Claims")[1].split("\n## ")[0]
    rows = [ln for ln in claims.splitlines() if ln.startswith("| C")]
    assert len(rows) > 20 and all(ln.count("|") == 9 for ln in rows)
    assert all(ln.split(" | ")[5].strip() for ln in rows)


@pytest.mark.parametrize("cmd", ["report"])
def test_report_help(cmd):
    assert CliRunner().invoke(app, [cmd, "--help"]).exit_code == 0
