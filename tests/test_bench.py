"""The benchmark runs end to end in its short mode and reports its figures (no thresholds: speed is
measured by ``doa bench``, never asserted in tests)."""

import json

import numpy as np
from typer.testing import CliRunner

from doa.bench import estimate_states, format_table, step_benchmarks
from doa.bisection import ClosedLoop
from doa.cli import app
from doa.rays import make_rays


def test_estimate_states_are_the_states_the_bisection_visits(mimo):
    loop = ClosedLoop(mimo, "stuck", "fca")
    D = make_rays("grid:4", mimo.C, 0, (0, 1), None).D
    states = estimate_states(loop, D[:1], 10_000)
    assert states.shape[1] == mimo.n and len(states) > 10
    assert loop.fused is not None  # restored after recording


def test_step_benchmarks_report_every_method(mimo):
    res = step_benchmarks(n_states=40, n_rays=2, cvxpy_states=0, plants=("mimo2x5",))
    methods = {(r["controller"], r["method"]) for r in res["steps"] if "error" not in r}
    assert {("fca", "step"), ("fca", "piqp"), ("standard", "step"), ("standard", "piqp")} <= methods
    assert all(r["median_us"] > 0 for r in res["steps"] if "median_us" in r)
    assert "| fca | step |" in format_table({**res, "throughput": [], "walls": []})


def test_bench_cli_json_short_without_walls():
    out = CliRunner().invoke(app, ["bench", "--short", "--no-walls", "--json"])
    assert out.exit_code == 0, out.output
    res = json.loads(out.output)
    assert res["mode"] == "short"
    assert {"steps", "ratios", "throughput", "walls", "machine"} <= set(res)
    assert np.isfinite([r["steps_per_s"] for r in res["throughput"]]).all()
