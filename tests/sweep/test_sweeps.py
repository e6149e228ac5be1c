"""Sweeps: expansion and validation, resume without recomputation, no stale rows, infeasible points, CLI."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from doa.cli.app import app
from doa.core.errors import JobError
from doa.plant.faultparams import apply_fault_params, derive_fault
from doa.plant.model import load_plant
from doa.sweep.sweeps import expand, read_sweep, run_sweep, sweep_from_table, sweep_param_names


def test_cartesian_product_in_the_order_written():
    names, points = expand({"N": [3, 5], "target": ["steady", "zero"]}, None, m=5)
    assert names == ("N", "target")
    assert points == ({"N": 3, "target": "steady"}, {"N": 3, "target": "zero"},
                      {"N": 5, "target": "steady"}, {"N": 5, "target": "zero"})
    names, points = expand(None, [{"N": 3}, {"Q_scale": 2.0, "N": 4}], m=5)
    assert names == ("N", "Q_scale") and points[1] == {"Q_scale": 2.0, "N": 4}


@pytest.mark.parametrize("grid, points, match", [
    ({"horizon": [3]}, None, r"unknown sweep parameter 'horizon'; valid: N, Q_scale, R_scale, W_p, max_iter, "
                             r"target, stuck_actuator, stuck_position, limit_scale, effectiveness_actuator, "
                             r"effectiveness, believed, detection_delay, disturbance_scale, mismatch_A, "
                             r"mismatch_B, stuck_error$"),
    ({}, None, "empty sweep.*valid: N, Q_scale"),
    ({"N": []}, None, "empty sweep: parameter 'N'"),
    (None, [], "empty sweep.*valid: N"),
    (None, None, "empty sweep.*valid parameters: N"),
    ({"N": [3]}, [{"N": 3}], "not both"),
    ({"N": [0]}, None, "N: got 0, expected a positive integer"),
    ({"Q_scale": [-1.0]}, None, "Q_scale: got -1.0"),
    ({"target": ["offset"]}, None, "target: got 'offset', expected one of steady, zero"),
    ({"W_p": [[1, 1]]}, None, "W_p: got .*expected 5 positive diagonal weights"),
    ({"stuck_actuator": [6]}, None, r"stuck_actuator: got 6, expected an actuator index in 1..5"),
    ({"limit_scale": [0.0]}, None, "limit_scale: got 0.0"),
    ({"N": [3, 3]}, None, "appears twice"),
    ({"max_iter": [0]}, None, "max_iter: got 0, expected a positive integer number of QP iterations per "
                              "sample or 'exact'"),
    ({"max_iter": ["fast"]}, None, "max_iter: got 'fast'"),
    ({"max_iter": [2.5]}, None, "max_iter: got 2.5"),
    ({"detection_delay": [-1]}, None, "detection_delay: got -1, expected a non-negative integer"),
    ({"detection_delay": [1.5]}, None, "detection_delay: got 1.5"),
    ({"detection_delay": [True]}, None, "detection_delay: got True"),
    ({"believed": ["stuk"]}, None, "believed: got 'stuk', expected one of none, stuck"),
    ({"believed": [3]}, None, "believed: got 3, expected one of none, stuck"),
    ({"effectiveness": [1.5]}, None, r"effectiveness: got 1.5, expected an effectiveness gain in \[0, 1\]"),
    ({"effectiveness_actuator": [2]}, None, "effectiveness_actuator: got 2 without effectiveness"),
])
def test_bad_sweeps_are_clear_errors(grid, points, match):
    """Each bad sweep is a one-line error naming the parameter, the value and what was expected."""
    with pytest.raises(JobError, match=match) as exc:
        expand(grid, points, m=5, fault_names=("none", "stuck"))
    assert "\n" not in str(exc.value)


def test_fault_parameters_derive_the_fault(mimo):
    stuck = mimo.fault("stuck")
    f = derive_fault(stuck, stuck_position=-0.25)
    assert f.stuck == ((1, -0.25),) and f.name == "stuck"
    f = derive_fault(mimo.fault("none"), stuck_actuator=4, stuck_position=0.5, limit_scale=0.5)
    assert f.stuck == ((3, 0.5),)
    np.testing.assert_array_equal(f.hi, 0.5 * mimo.fault("none").hi)
    derived = apply_fault_params(mimo, {"stuck_position": -0.25}, ("stuck",))
    assert derived.fault("stuck").stuck == ((1, -0.25),) and derived.content_hash != mimo.content_hash
    assert apply_fault_params(mimo, {}) is mimo
    with pytest.raises(JobError, match="valid: stuck_actuator, stuck_position, limit_scale"):
        apply_fault_params(mimo, {"position": 1.0})


@pytest.fixture
def scalar_sweep(tmp_path, scalar_plant_file):
    """A sweep table over the scalar anti-stable plant (two rays: +1 and -1)."""
    plant = scalar_plant_file(lam=1.5, N=5, Q=10.0)
    dirs = tmp_path / "dirs.csv"
    dirs.write_text("1\n-1\n")

    def make(grid=None, points=None, **kw):
        table = {"plant": str(plant), "faults": ["none"], "directions": str(dirs), "tol": 1e-3, "jobs": 1,
                 "out": str(tmp_path / "sweep.parquet"), **kw}
        if grid is not None:
            table["grid"] = grid
        if points is not None:
            table["points"] = points
        return sweep_from_table(table, tmp_path / "job.toml")[0]

    return make


def test_resume_recomputes_nothing_and_a_changed_value_reuses_no_stale_row(scalar_sweep):
    one = run_sweep(scalar_sweep(grid={"N": [2]}))
    assert one.attrs["computed"] == 4 and len(one) == 4  # 2 rays x 2 controllers
    two = run_sweep(scalar_sweep(grid={"N": [2, 8]}))
    assert two.attrs["computed"] == 4  # only the new point's rays
    np.testing.assert_array_equal(two[two.N == 2].r_lo.to_numpy(), one.r_lo.to_numpy())
    again = run_sweep(scalar_sweep(grid={"N": [2, 8]}))
    assert again.attrs["computed"] == 0
    assert again.drop(columns="wall_s").equals(two.drop(columns="wall_s"))
    changed = run_sweep(scalar_sweep(grid={"N": [2, 3]}))
    assert changed.attrs["computed"] == 4  # N = 3 is searched afresh
    assert sorted(changed.N.unique()) == [2, 3] and (changed[changed.N == 3].n_sims > 0).all()
    assert changed.attrs["config_hash"] != two.attrs["config_hash"]
    stored = read_sweep(changed.attrs["path"])
    assert stored.attrs["sweep_params"] == ["N"] and stored.N.dtype == np.int64
    assert set(stored.columns) >= {"N", "r_lo", "ray", "controller"}


def test_w_p_reaches_fca_only_and_standard_rows_are_shared(scalar_sweep):
    df = run_sweep(scalar_sweep(grid={"W_p": [[1, 1, 1], [1, 1, 4]]}))
    assert df.attrs["computed"] == 2 * 2 + 2  # fca twice, standard once (W_p does not reach it)
    std = df[df.controller == "standard"]
    assert std.W_p.nunique() == 2
    np.testing.assert_array_equal(std[std.W_p == "[1, 1, 1]"].r_lo.to_numpy(),
                                  std[std.W_p == "[1, 1, 4]"].r_lo)


def test_infeasible_points_are_recorded_not_simulated(scalar_sweep):
    # stuck actuator 3 at +0.5 with the others in [-0.2, 0.2]: u1 + u2 = -0.5 is out of reach
    sweep = scalar_sweep(grid={"limit_scale": [1.0, 0.2]}, faults=["stuck"])
    df = run_sweep(sweep)
    assert sorted(df.limit_scale.unique()) == [1.0]
    bad = read_sweep(df.attrs["path"]).attrs["infeasible"]
    assert {(b["limit_scale"], b["controller"]) for b in bad} == {(0.2, "fca"), (0.2, "standard")}
    assert all("not" in b["reason"] for b in bad)


def test_unknown_job_field_names_the_sweep_table(scalar_sweep):
    with pytest.raises(JobError, match=r"unknown field\(s\) \['horizon'\] in \[sweep\]"):
        scalar_sweep(grid={"N": [2]}, horizon=3)
    with pytest.raises(JobError, match=r"field 'sweep.tol'"):
        scalar_sweep(grid={"N": [2]}, tol="small")


def test_cli_run_summarize_and_plot_a_sweep(tmp_path, scalar_plant_file):
    plant = scalar_plant_file(lam=1.5, N=5, Q=10.0)
    dirs = tmp_path / "dirs.csv"
    dirs.write_text("1\n-1\n")
    out = tmp_path / "s.parquet"
    job = tmp_path / "sweep.toml"
    job.write_text(f'[sweep]\nplant = "{plant}"\nfaults = ["none", "stuck"]\ndirections = "{dirs}"\n'
                   f'jobs = 1\ntol = 1e-2\nout = "{out}"\n[sweep.grid]\nN = [2, 4]\n'
                   'limit_scale = [1.0, 0.2]\n')
    runner = CliRunner()
    res = runner.invoke(app, ["run", str(job)])
    assert res.exit_code == 0, res.output
    assert "infeasible: stuck" in res.output and "24 rays searched" in res.output  # 2 N x (8 + 4) rows
    assert (tmp_path / "s-vs-N.png").is_file() and f"wrote {tmp_path / 's-vs-N.png'}" in res.output  # beside
    res = runner.invoke(app, ["summarize", str(out), "--json"])
    assert res.exit_code == 0, res.output
    recs = json.loads(res.output)
    assert len(recs) == 2 * 2 * 2 * 2  # 4 points x 2 faults x 2 controllers, 4 of them infeasible
    assert sum(1 for r in recs if (r.get("note") or "").startswith("infeasible")) == 4
    assert {r["N"] for r in recs} == {2, 4}
    res = runner.invoke(app, ["plot", str(out), "--out-dir", str(tmp_path / "fig")])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "fig" / "s-vs-N.png").is_file()  # named after the results file s.parquet
    assert (tmp_path / "fig" / "s-summary.md").is_file()
    res = runner.invoke(app, ["summarize", str(out)])
    assert res.exit_code == 0 and res.output.startswith("| N | limit_scale | fault | controller |")


def test_every_sweep_parameter_has_a_column_type():
    from doa.sweep.sweeps import column_types

    assert set(column_types()) == set(sweep_param_names())


def test_plain_estimate_is_summarized_too(tmp_path, scalar_plant_file):
    from doa import EstimateConfig, estimate
    from doa.results.metrics import summarize_file

    plant = scalar_plant_file(lam=1.5, N=5, Q=1000.0)
    dirs = tmp_path / "dirs.csv"
    dirs.write_text("1\n-1\n")
    df = estimate(EstimateConfig(plant=str(plant), faults=("none",), rays="grid:2", directions=str(dirs),
                                 jobs=1, out=str(tmp_path / "e.parquet")))
    table = summarize_file(df.attrs["path"])
    assert list(table.controller) == ["fca", "standard"]
    assert table.mean_r_over_ncr.between(0.999, 1.0).all()  # aggressive MPC reaches the NCR (oracle test)
    assert load_plant(str(plant)).n == 1


def test_sweep_job_reports_through_its_callback_and_prints_nothing(tmp_path, scalar_plant_file, capsys):
    from doa.sweep.sweeps import sweep_job

    plant = scalar_plant_file(lam=1.5, N=5, Q=10.0)
    dirs = tmp_path / "dirs.csv"
    dirs.write_text("1\n-1\n")
    table = {"plant": str(plant), "faults": ["none", "stuck"], "directions": str(dirs), "tol": 1e-2,
             "jobs": 1,
             "out": str(tmp_path / "out" / "lim.parquet"), "grid": {"limit_scale": [1.0, 0.2]}}
    events = []
    res = sweep_job(table, tmp_path / "job.toml", on_event=lambda kind, ev: events.append((kind, ev)))
    assert capsys.readouterr() == ("", "")  # the library never prints
    assert [k for k, _ in events] == ["run"] * 4 and [ev["index"] for _, ev in events] == [0, 1, 2, 3]
    # stuck actuator 3 at +0.5 with the others in [-0.2, 0.2] cannot hold the origin: infeasible, not run
    assert [ev["infeasible"] for _, ev in events] == [[], [], ["stuck"], ["stuck"]]
    computed = sum(ev["computed"] for _, ev in events)
    assert computed == res.rows.attrs["computed"] == len(res.rows) == 2 * 2 * 2 + 2 * 2
    assert {p.name for p in res.figures} == {"lim-vs-limit_scale.png", "lim-summary.md"}  # SVG on request
    assert all(p.parent == tmp_path / "out" for p in res.figures)  # beside the results file
    assert list(res.summary.columns[:3]) == ["limit_scale", "fault", "controller"]


# ------------------------------------------------------------------ what the controller knows, budgets, gains

WEAK = '[faults.weak]\ndescription = "actuator 2 at half effectiveness"\neffectiveness = [1.0, 0.5, 1.0]\n'
# a sweep point's searches start from the previous point's radii: the same brackets, other run counters
ROW = ["fault", "controller", "ray", "r_lo", "r_hi", "r_ncr", "status", "r_undecided", "r_bounded",
       "believed", "detection_delay"]
COUNTERS = ["n_sims", "n_steps", "n_bisect"]


@pytest.fixture
def knowing(tmp_path, scalar_plant_file):
    """``(sweep(grid, points, faults), plain(**config))`` on the scalar plant with a fault ``weak`` too."""
    from doa import EstimateConfig, estimate

    plant = scalar_plant_file(lam=1.5, N=5, Q=10.0)
    plant.write_text(plant.read_text() + WEAK)
    dirs = tmp_path / "dirs.csv"
    dirs.write_text("1\n-1\n")
    common = {"plant": str(plant), "directions": str(dirs), "tol": 1e-3, "jobs": 1}

    def sweep(grid=None, points=None, faults=("weak",)):
        table = {**common, "faults": list(faults), "out": str(tmp_path / "sweep.parquet")}
        table.update({"grid": grid} if grid is not None else {"points": points})
        return run_sweep(sweep_from_table(table, tmp_path / "job.toml")[0])

    def plain(name="plain", **kw):
        return estimate(EstimateConfig(**{**common, "out": str(tmp_path / f"{name}.parquet"), **kw}))

    return sweep, plain


def _rows(df):
    return df[ROW].reset_index(drop=True)


def test_each_sweep_point_equals_a_plain_estimate_with_its_settings(knowing):
    """Delay, budget, belief and gain reach the estimate exactly as the estimate's own options do."""
    sweep, plain = knowing
    points = [{"detection_delay": 3}, {"max_iter": 4}, {"believed": "none"},
              {"effectiveness": 0.25, "believed": "none"}, {"max_iter": "exact"}]
    df = sweep(points=points)
    assert df.attrs["sweep_params"] == ["detection_delay", "max_iter", "believed", "effectiveness"]
    same = [(df.detection_delay == 3, plain("d", faults=("weak",), detection_delay=3)),
            (df.max_iter == "4", plain("b", faults=("weak",), params={"max_iter": 4})),
            ((df.believed == "none") & df.effectiveness.isna(), plain("w", faults=("weak",),
                                                                      believed="none")),
            (df.effectiveness == 0.25, plain("e", faults=("weak",), believed="none",
                                             fault_params={"effectiveness": 0.25})),
            (df.max_iter == "exact", plain("x", faults=("weak",)))]
    for mask, ref in same:
        assert mask.sum() == 4 and _rows(df[mask]).equals(_rows(ref))
    first = df[same[0][0]].reset_index(drop=True)  # no previous point: the plain estimate's searches
    assert first[COUNTERS].equals(same[0][1][COUNTERS].reset_index(drop=True))
    assert (df[df.max_iter == "4"].status == "ok_simulated").all()  # budgeted: verdicts by simulation
    assert (df[df.believed == "none"].believed == "none").all() and df.detection_delay.dtype == np.int64
    # the settings matter here (else the comparison above could not fail)
    exact = df[df.max_iter == "exact"].r_lo.to_numpy()
    for mask, _ in same[:4]:
        assert not np.array_equal(df[mask].r_lo.to_numpy(), exact) or \
            not np.array_equal(df[mask].n_steps.to_numpy(), df[df.max_iter == "exact"].n_steps.to_numpy())


def test_detection_delay_zero_is_no_delay_with_the_same_hash(knowing):
    """``detection_delay = 0`` is the estimate of instant knowledge: same rows, same configuration hash."""
    sweep, plain = knowing
    df = sweep(grid={"detection_delay": [0, 2]}, faults=("stuck",))
    ref = plain(faults=("stuck",))
    assert _rows(df[df.detection_delay == 0]).equals(_rows(ref))
    for c in ("fca", "standard"):  # each run of K = 0 is the plain estimate of its controller, same hash
        assert plain(c, faults=("stuck",), controllers=(c,
                                                        )).attrs["config_hash"] in df.attrs["config"]["runs"]
    late = df[df.detection_delay == 2]
    assert (late.n_steps.to_numpy() != ref.n_steps.to_numpy()).any()  # the delay changes the runs


def test_gain_one_is_the_nominal_fault_and_a_gain_is_the_plant_files_fault(knowing):
    """``effectiveness = 1`` turns ``weak`` back into ``none``; 0.5 is ``weak`` itself (same rows)."""
    sweep, plain = knowing
    df = sweep(grid={"effectiveness": [1.0, 0.5, 0.0]})
    cols = [c for c in ROW if c not in ("fault", "believed")]
    nominal, weak = plain("n", faults=("none",)), plain("k", faults=("weak",))
    assert df[df.effectiveness == 1.0][cols].reset_index(drop=True).equals(nominal[cols])
    assert _rows(df[df.effectiveness == 0.5]).equals(_rows(weak))
    assert (nominal.r_ncr.to_numpy() > weak.r_ncr.to_numpy()).all()  # the gain matters: v in [-3, 3] vs 2.5
    lost = df[df.effectiveness == 0.0]  # actuator 2 lost: v in [-2, 2], the NCR of x+ = 1.5 x + v is |x| < 4
    np.testing.assert_allclose(lost.r_ncr.to_numpy(), 4.0, rtol=1e-5)


def test_belief_and_budget_columns_and_infeasible_points(knowing):
    """Swept belief columns keep the results' types; infeasible points carry their belief values."""
    sweep, _ = knowing
    df = sweep(grid={"limit_scale": [1.0, 0.2], "detection_delay": [0, 1]}, faults=("stuck",))
    stored = read_sweep(df.attrs["path"])
    assert stored.detection_delay.dtype == np.int64 and stored.attrs["sweep_params"] == ["limit_scale",
                                                                                        "detection_delay"]
    bad = stored.attrs["infeasible"]
    assert sorted((b["detection_delay"], b["controller"]) for b in bad) == [(0, "fca"), (0, "standard"),
                                                                            (1, "fca"), (1, "standard")]
    from doa.results.metrics import summarize

    table = summarize(stored, bad)
    assert list(table.columns[:4]) == ["limit_scale", "detection_delay", "fault", "controller"]
    assert table.note.fillna("").str.startswith("infeasible").sum() == 4


def test_sweeps_without_the_new_parameters_keep_their_run_names_and_hashes():
    """The run files of jobs/horizon-sweep.toml are named as before (the belief enters only when set)."""
    import hashlib

    from doa.core.jobfiles import read_job
    from doa.estimator.batch import prepare
    from doa.sweep.sweeps import plan

    from ..conftest import REPO

    sweep, _ = sweep_from_table(*read_job(REPO / "jobs/horizon-sweep.toml")[1:])
    for run in plan(sweep)[:4]:
        legacy = json.dumps({"c": run.controller, "params": run.config.params, "fault_params": {},
                             "faults": list(run.config.faults)}, sort_keys=True)
        digest = hashlib.sha256(legacy.encode()).hexdigest()[:16]
        assert run.config.out.endswith(f"{run.controller}-{digest}.parquet")
        record = prepare(run.config).record
        assert not {"believed", "detection_delay", "rates"} & set(record)
