"""Scenario jobs: a short ADMIRE run of Example 1, the event schedule, tables, regions, errors, the CLI."""

import tomllib

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from doa.cli.app import app
from doa.core.errors import DoaError
from doa.simulation.runs import cost_js
from doa.simulation.scenario_figures import region_polygons
from doa.simulation.scenarios import classify, parse_scenario, read_records, run_scenario, scenario_tables

from ..conftest import REPO


def _job(name):
    return tomllib.loads((REPO / "jobs" / f"{name}.toml").read_text())["scenario"]


def _short_admire():
    """Example 1 compressed to 4 s: tighter at 1 s, reset at 1.5 s, stick at 2.5 s, reset at 3 s."""
    t = _job("example1-admire")
    t["duration_s"] = 4.0
    t["events"] = [{"t_s": 1.0, "kind": "fault", "fault": "tighter"}, {"t_s": 1.5, "kind": "reset"},
                   {"t_s": 2.5, "kind": "fault", "fault": "none"},
                   {"t_s": 2.5, "kind": "stick", "actuator": 2},
                   {"t_s": 3.0, "kind": "reset"}]
    spans = [(0, 1), (1, 2.5), (2.5, 4)]
    t["segment"] = [dict(s, from_s=a, to_s=b) for s, (a, b) in zip(t["segment"], spans, strict=True)]
    return t


@pytest.fixture(scope="module")
def admire_run():
    sc = parse_scenario(_short_admire(), REPO / "jobs" / "example1-admire.toml")
    return sc, run_scenario(sc)


def test_short_admire_scenario_follows_its_schedule(admire_run):
    sc, df = admire_run
    assert set(df.method) == {"standard", "fca", "qp"}
    for key, rec in df.groupby("method"):
        assert len(rec) == sc.steps == 80
        X = rec[[f"x_{i}" for i in range(5)]].to_numpy()
        np.testing.assert_allclose(X[0], sc.x0)
        np.testing.assert_allclose(X[30], sc.x0)  # reset at 1.5 s = sample 30
        np.testing.assert_allclose(X[60], sc.x0)
        u1 = rec.u_1.to_numpy()
        assert np.all(u1[50:] == u1[49]), f"{key}: actuator 2 must stay where it was at t = 2.5 s"
        assert np.all(rec.lo_0.to_numpy()[20:50] == np.deg2rad(-11.0))  # tighter canard limit
        u = rec[[f"u_{i}" for i in range(4)]].to_numpy()
        assert np.all(u >= rec[[f"lo_{i}" for i in range(4)]].to_numpy() - 1e-12)
        assert np.all(u <= rec[[f"hi_{i}" for i in range(4)]].to_numpy() + 1e-12)
    gap = {k: np.abs(r[["vd_0", "vd_1", "vd_2"]].to_numpy() - r[["v_0", "v_1", "v_2"]].to_numpy()).max()
           for k, r in df.groupby("method")}
    assert gap["fca"] < 1e-9 and gap["standard"] < 1e-9
    assert gap["qp"] > 1e-3  # x0 asks for more than the actuators can give: QP's least-violation u


def test_tables_carry_measured_and_paper_values(admire_run):
    sc, df = admire_run
    tabs = scenario_tables(df, sc)
    assert set(tabs) == {"1", "2", "3"}
    t2 = tabs["2"].set_index("key")
    assert t2.loc["qp", "paper_J_s"] == "Unstable" and t2.loc["fca", "paper_J_s"] == 27.33
    rec = df[df.method == "fca"]
    assert t2.loc["fca", "J_s"] == pytest.approx(cost_js(rec, sc.plant, 20, 50))
    seg = rec[(rec.t >= 20) & (rec.t < 50)]
    assert t2.loc["fca", "median_us"] == pytest.approx(seg.solve_us.median())
    assert (tabs["1"].stability.isin(["stable", "bounded", "unstable"])).all()


def _fake(errors):
    e = np.asarray(errors, dtype=float)
    return pd.DataFrame({"y_0": e, "w_0": np.zeros_like(e)})


class _P:
    k = 1


@pytest.mark.parametrize("errors, expected", [
    (np.exp(-np.arange(100) / 5.0), "stable"),
    (np.exp(np.arange(100) / 30.0), "unstable"),
    (np.r_[1.0, np.full(99, 0.2)], "bounded"),
])
def test_classify(errors, expected):
    assert classify(_fake(errors), _P, True, None) == expected


def test_classify_stopped_and_unreached():
    assert classify(_fake([1.0]), _P, True, "blew_up") == "unstable"
    assert classify(_fake([]), _P, False, None) == "not reached"


def test_fig9_regions_contain_the_chosen_virtual_control():
    t = _job("example2-robot")
    t["duration_s"] = 3.0
    t["method"] = [m for m in t["method"] if m["key"] == "dfca-eq33"]
    t["segment"] = []
    sc = parse_scenario(t, REPO / "jobs" / "example2-robot.toml")
    df = run_scenario(sc)
    polys = region_polygons(df, sc, "dfca-eq33", range(20, 25))
    assert [p[0] for p in polys] == [20, 21, 22, 23, 24]
    from matplotlib.path import Path as MPath

    for _, V, vd in polys:
        assert MPath(V).contains_point(vd, radius=1e-9) or np.min(np.linalg.norm(V - vd, axis=1)) < 1e-9


@pytest.mark.parametrize("edit, message", [
    (lambda t: t.update(x0_deg=[1.0, 2.0]), "field 'scenario.x0': got 2 values, expected 5"),
    (lambda t: t.update(colour="red"), r"unknown field\(s\) \['colour'\] in \[scenario\]"),
    (lambda t: t["events"].append({"t_s": 1.0, "kind": "stick", "actuator": 9}),
     r"field 'scenario.events\[5\].actuator': got 9, expected an actuator in 1..4"),
    (lambda t: t["events"].append({"t_s": 1.0, "kind": "explode"}),
     "got 'explode', expected fault, stick or reset"),
    (lambda t: t["method"][0].update(controller="lqr"), "field 'scenario.method.controller': got 'lqr'"),
    (lambda t: t["method"][0].update(fault="broken"), "unknown fault of plant 'admire': 'broken'"),
    (lambda t: t["segment"][0].update(to_s=99.0), r"got \[0.0, 99.0\], expected 0 <= from_s < to_s <= 75.0"),
    (lambda t: t.update(reference={"kind": "square"}), "'scenario.reference.kind': got 'square'"),
])
def test_bad_scenario_is_one_named_error(edit, message):
    t = _job("example1-admire")
    edit(t)
    with pytest.raises(DoaError, match=message):
        parse_scenario(t, REPO / "jobs" / "example1-admire.toml")


def test_doa_run_scenario_job(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    text = (REPO / "jobs" / "example1-admire.toml").read_text().replace("duration_s = 75.0",
                                                                        "duration_s = 2.0")
    text = text.replace('"../results/', '"results/')  # beside the copy (outputs stay under its folder)
    text = "\n".join(ln for ln in text.splitlines() if "t_s = " not in ln or "t_s = 25.0" in ln)
    text = text.replace("{ t_s = 25.0, kind = \"fault\", fault = \"tighter\" },",
                        "{ t_s = 1.0, kind = \"fault\", fault = \"tighter\" },")
    text = text.replace("to_s = 25.0", "to_s = 1.0").replace("from_s = 25.0", "from_s = 1.0")
    text = text.replace("to_s = 50.0", "to_s = 2.0").replace("from_s = 50.0", "from_s = 1.5")
    text = text.replace("to_s = 75.0", "to_s = 2.0")
    job = tmp_path / "short.toml"
    job.write_text(text)
    res = CliRunner().invoke(app, ["run", str(job)])
    assert res.exit_code == 0, res.output
    assert "Table 1" in res.output and "Constrained MPC with FCA" in res.output
    df = read_records(tmp_path / "results" / "example1-admire.parquet")
    assert len(df) == 3 * 40 and df.attrs["scenario"]["plant"] == "admire"


def test_scenario_job_reports_through_its_callback_and_prints_nothing(tmp_path, capsys, monkeypatch):
    import os
    import stat

    from doa.simulation.scenario_jobs import run_scenario_job

    t = _short_admire()
    t["duration_s"], t["events"], t["segment"] = 1.0, [], [dict(t["segment"][0], from_s=0.0, to_s=1.0)]
    t["out"], t["figures"] = str(tmp_path / "ex1.parquet"), str(tmp_path / "figs")
    monkeypatch.chdir(tmp_path)  # a job's outputs stay under its folder or the working folder
    events = []
    res = run_scenario_job(t, REPO / "jobs" / "example1-admire.toml",
                           on_event=lambda k, ev: events.append((k, ev)))
    assert capsys.readouterr() == ("", "")  # the library never prints
    assert [(k, ev["key"], ev["index"], ev["total"], ev["samples"]) for k, ev in events] == [
        ("method", key, i, 3, 20) for i, key in enumerate(["standard", "fca", "qp"])]
    assert res.path.resolve() == (tmp_path / "ex1.parquet").resolve()
    assert len(read_records(res.path)) == 3 * 20 == len(res.records)
    assert list(res.tables) == ["1"] and list(res.tables["1"].key) == ["standard", "fca", "qp"]
    assert {p.name for p in res.figures} == {"fig2-standard.png", "fig3-fca.png", "fig4-qp.png",
                                             "overlay-example1-admire.png"}
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(os.stat(res.path).st_mode) == 0o666 & ~mask  # not 0600
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ex1.parquet", "figs"]  # no temporary left
