"""The benchmark runs end to end in its short mode and reports its figures (no thresholds: speed is
measured by ``doa bench``, never asserted in tests)."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from doa.bench.run import estimate_states, format_table, step_benchmarks
from doa.cli.app import app
from doa.estimator.bisection import ClosedLoop
from doa.estimator.rays import make_rays


def test_estimate_states_are_the_states_the_bisection_visits(mimo):
    loop = ClosedLoop(mimo, "stuck", "fca")
    D = make_rays("grid:4", mimo.C, 0, (0, 1), None).D
    states = estimate_states(loop, D[:1], 10_000)
    assert states.shape[1] == mimo.n and len(states) > 10
    assert loop.fused is not None  # restored after recording
    few = estimate_states(ClosedLoop(mimo, "stuck", "fca"), D, 7)  # stopped at the limit: the same states
    np.testing.assert_array_equal(few, states[:7])


def test_step_benchmarks_report_every_method(mimo):
    res = step_benchmarks(n_states=40, n_rays=2, cvxpy_states=0, plants=("mimo2x5",))
    methods = {(r["controller"], r["method"]) for r in res["steps"] if "error" not in r}
    assert {("fca", "step"), ("fca", "piqp"), ("standard", "step"), ("standard", "piqp")} <= methods
    assert all(r["median_us"] > 0 for r in res["steps"] if "median_us" in r)
    assert "| fca | step |" in format_table({**res, "throughput": [], "walls": []})


# fast counterpart: test_step_benchmarks_report_every_method, test_fused_step_and_sweep_rows_are_measured
@pytest.mark.slow
def test_bench_cli_json_short_without_walls():
    out = CliRunner().invoke(app, ["bench", "--short", "--no-walls", "--json"])
    assert out.exit_code == 0, out.output
    res = json.loads(out.output)
    assert res["mode"] == "short"
    assert {"steps", "ratios", "throughput", "walls", "machine"} <= set(res)
    assert np.isfinite([r["steps_per_s"] for r in res["throughput"]]).all()


def test_targets_compare_each_figure_with_its_target():
    from doa.bench.targets import format_targets, targets

    res = {"throughput": [{"controller": "fca", "us_per_step": 0.8, "rays": "grid:32"},
                          {"controller": "standard", "us_per_step": 3.0, "rays": "grid:32"}],
           "walls": [{"what": "estimate mimo2x5 stuck grid:32", "speedup_2_over_1": 1.35,
                      "jobs1": {"wall_s": 2.7}, "jobs2": {"wall_s": 2.0}},
                     {"what": "run jobs/figs10-12.toml", "speedup_2_over_1": 1.4,
                      "jobs1": {"wall_s": 14.0}, "jobs2": {"wall_s": 10.0}},
                     {"what": "estimate mimo2x5 stuck sphere:1024 fca", "speedup_2_over_1": 1.81,
                      "jobs1": {"wall_s": 18.1}, "jobs2": {"wall_s": 10.0}}],
           "runs_per_ray": [{"plant": "mimo2x5", "rays": "sphere:128", "fault": "stuck", "tol": 1e-4,
                             "controller": "fca", "runs_per_ray": 6.5, "bisection_runs_per_ray": 3.5,
                             "plain_runs_per_ray": 17.1, "rays_ending_at_r_ncr": 79}],
           "ratios": [{"plant": "admire", "controller": "standard", "piqp_over_step": 12.0}],
           "sweep": {"rays": "sphere:4096", "runs": 18, "cores": 2, "extrapolated_s": 200.0}}
    met = {r["what"].split(":")[0].split(" (")[0]: r["met"] for r in targets(res)}
    assert met["MPC steps inside an estimate"] is False  # standard above 1 µs
    assert met["estimate mimo2x5 stuck grid"] is True  # 1.35 >= 0.95
    assert met["run jobs/figs10-12.toml"] is False  # 1.4 < 1.5
    assert met["estimate mimo2x5 stuck sphere"] is True  # 1.81 >= 1.8
    assert met["runs per ray, mimo2x5 sphere"] is False  # 6.5 > 6
    assert met["ADMIRE standard step vs the straightforward piqp step"] is True
    assert met["stuck sweep at sphere"] is False
    assert "| ✗ |" in "\n".join(format_targets(targets(res)))


def test_fused_step_and_sweep_rows_are_measured():
    from doa.bench.targets import fused_step, sweep_extrapolation

    rows = fused_step(reps=50)
    assert {r["controller"] for r in rows} == {"fca", "standard"}
    assert all(r["numpy_us"] > 0 and r["rows"] > r["cols"] for r in rows)
    sw = sweep_extrapolation((0.0,), 1, 8, n_positions=9)
    assert sw["extrapolated_s"] > 0 and set(sw["s_per_ray"]) == {"fca", "standard"}


def test_amdahl_bound_and_the_estimate_phase_line(tmp_path):
    from doa.bench.walls import _PHASE, amdahl_bound

    assert amdahl_bound(10.0, 6.0) == 10.0 / 7.0  # 4 s that stay, 6 s split in two
    assert amdahl_bound(10.0, 0.0) == 1.0 and amdahl_bound(10.0, 10.0, 4) == 4.0
    out = CliRunner().invoke(app, ["estimate", "--plant", "mimo2x5", "--fault", "stuck", "--rays", "grid:2",
                                   "--jobs", "1", "--no-figure", "--quiet",
                                   "--out", str(tmp_path / "r.parquet")])
    assert out.exit_code == 0, out.output
    m = _PHASE.search(out.output)  # the line the bench reads its estimate phase from
    assert m is not None and float(m.group(1)) >= 0.0, out.output


def test_targets_show_the_phase_bound_and_the_first_ray():
    from doa.bench.targets import targets

    res = {"walls": [{"what": "estimate mimo2x5 stuck grid:32", "speedup_2_over_1": 1.1,
                      "phase_speedup_2_over_1": 1.8, "amdahl_bound_2": 1.26,
                      "jobs1": {"wall_s": 2.9, "estimate_phase_s": 1.2},
                      "jobs2": {"wall_s": 2.6, "estimate_phase_s": 0.7}}],
           "first_ray": {"to_first_ray_s": 0.9, "interpreter_s": 0.04, "cli_import_s": 0.07,
                         "first_ray_start_s": 0.8, "first_ray_end_s": 0.86, "first_ray_s": 0.06}}
    rows = {r["what"]: r for r in targets(res)}
    w = rows["estimate mimo2x5 stuck grid:32: --jobs 2 over --jobs 1 (whole process)"]
    assert "estimate phase 1.8×" in w["now"] and "bound 1.26×" in w["now"]
    assert w["met"] is True and w["target"] == "≥ 0.95×"  # the default estimate: never slower with two
    fr = rows["fresh `doa estimate` process to the end of its first ray (--jobs 1)"]
    assert fr["met"] is False and fr["now"].startswith("0.9 s") and fr["target"] == "≤ 0.5 s"


def test_runs_per_ray_counts_the_plain_bisection_exactly():
    """The plain count from the bracket equals a plain bisection run beside it (rays that are intervals)."""
    from doa.bench.targets import _plain_radii
    from doa.estimator.bisection import STAR_CHECK
    from tests.estimator.test_bisection import _Loop, _plain  # the tests' reference bisection

    for b in (0.3, 2.2, 7.9, 8.0):
        for tol in (1e-2, 1e-4):
            loop = _Loop(lambda r, b=b: "converged" if r < b else "diverged", 8.0)
            lo, hi, *_ = _plain(lambda r, loop=loop: loop.run(np.array([r, 0.0]))[0], 8.0, tol)
            assert _plain_radii(8.0, tol, lo) + len(STAR_CHECK) == len(loop.radii)


def test_zoo_and_the_issue_rows_are_in_the_targets():
    """The plant zoo (one row per plant and controller), box6 against the plain loop, the recorded QPs."""
    from doa.bench.run import box6_vs_plain
    from doa.bench.targets import targets
    from doa.bench.zoo import format_zoo, qp_replay_rows, zoo

    z = zoo("sphere:2", plants=("box6", "planar_robot"))
    ok = [r for r in z if "us_per_step" in r]
    assert {(r["plant"], r["controller"]) for r in ok} == {("box6", "fca"), ("box6", "standard")}
    assert all(r["runs_per_ray"] >= 1 and sum(r["statuses"].values()) == 2 for r in ok)
    assert all(r["cpu_us_per_step"] > 0 and r["steps_per_ray"] > 0 for r in ok)  # CPU time of real steps
    assert any(r["plant"] == "planar_robot" and "error" in r for r in z)  # refused: B(x) not constant
    res = {"zoo": z, "box6_vs_plain": box6_vs_plain(short=True), "qp_replay": qp_replay_rows(rays="sphere:2")}
    assert all(r["cache_max_error"] < 1e-8 and r["qps"] > 0 for r in res["qp_replay"])
    whats = [r["what"] for r in targets(res)]
    assert sum(w.startswith("decoupled 6-mode plant") for w in whats) == 2
    assert sum(w.startswith("in-search µs per QP") for w in whats) == 2
    assert any(w.startswith("plant zoo") for w in whats)
    text = "\n".join(format_zoo(res))
    assert "| plant zoo |" in text and "| recorded QPs |" in text and "planar_robot" in text


def test_the_zoo_row_is_decided_by_cpu_time_with_the_wall_beside_it():
    """The slowest-over-fastest ratio of CPU µs per step (the wall µs of a short search follow the load)."""
    from doa.bench.targets import _zoo_targets

    zoo = [{"plant": "a", "controller": "fca", "us_per_step": 900.0, "cpu_us_per_step": 120.0},
           {"plant": "b", "controller": "fca", "us_per_step": 50.0, "cpu_us_per_step": 40.0}]
    row = next(r for r in _zoo_targets({"zoo": zoo}) if r["what"].startswith("plant zoo"))
    assert row["now"].startswith("3.0×") and "wall 900.0 / 50.0 µs" in row["now"] and row["met"]
    for r in zoo:  # an older JSON without the CPU column: the wall decides
        del r["cpu_us_per_step"]
    row = next(r for r in _zoo_targets({"zoo": zoo}) if r["what"].startswith("plant zoo"))
    assert row["now"].startswith("18.0×") and not row["met"]
