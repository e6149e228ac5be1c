"""Every user-facing entry answers bad input with one line naming the field and the value, exit code 2."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from doa.cli.app import app

from ..conftest import REPO

runner = CliRunner()
MIMO = (REPO / "plants" / "mimo2x5.toml").read_text()


def plant_variant(tmp_path, old: str, new: str) -> str:
    assert old in MIMO, old
    p = tmp_path / "variant.toml"
    p.write_text(MIMO.replace(old, new))
    return str(p)


def job_file(tmp_path, body: str) -> str:
    p = tmp_path / "job.toml"
    p.write_text(body)
    return str(p)


def dirs_file(tmp_path, rows) -> str:
    p = tmp_path / "dirs.csv"
    np.savetxt(p, np.atleast_2d(rows), delimiter=",")
    return str(p)


def not_our_parquet(tmp_path) -> str:
    p = tmp_path / "foreign.parquet"
    pd.DataFrame({"a": [1, 2]}).to_parquet(p)
    return str(p)


def not_parquet(tmp_path) -> str:
    p = tmp_path / "text.parquet"
    p.write_text("hello")
    return str(p)


def text_file(tmp_path, text: str, name: str = "dirs.csv") -> str:
    p = tmp_path / name
    p.write_text(text)
    return str(p)


def fifo(tmp_path) -> str:
    """A named pipe: like /dev/null, not a regular file (the test never touches a real device)."""
    import os

    p = tmp_path / "pipe.parquet"
    os.mkfifo(p)
    return str(p)


def _tiny_results(tmp_path, name: str):
    from doa import EstimateConfig, estimate

    out = tmp_path / name
    estimate(EstimateConfig(plant="mimo2x5", faults=("stuck",), controllers=("fca",), rays="grid:4", tol=0.1,
                            jobs=1, out=str(out)))
    return out


def _rewrite(path, change) -> str:
    """Rewrite a results file with valid checksums after ``change(df)``: what no checksum can catch."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    df = change(table.to_pandas())
    pq.write_table(pa.Table.from_pandas(df, schema=table.schema, preserve_index=False), path,
                   write_page_checksum=True)
    return str(path)


def short_results(tmp_path) -> str:
    return _rewrite(_tiny_results(tmp_path, "short.parquet"), lambda df: df.iloc[:3])


def flipped_results(tmp_path) -> str:
    def flip(df):
        df.loc[0, "r_lo"] = df.loc[0, "r_hi"] * 2
        return df

    return _rewrite(_tiny_results(tmp_path, "flipped.parquet"), flip)


EST = ["estimate", "--rays", "grid:4", "--tol", "0.1", "--jobs", "1", "--no-figure", "--quiet"]

CASES = {
    # name: (argv builder, expected fragment of the one-line message)
    "malformed plant TOML": (
        lambda t: EST + ["--plant", plant_variant(t, "sampling_time = 1.0", "sampling_time = = 1")],
        "malformed TOML"),
    "malformed job TOML": (lambda t: ["run", job_file(t, "[estimate\nplant = 1")], "malformed TOML"),
    "missing plant field": (lambda t: EST + ["--plant", plant_variant(t, 'kind = "transfer_matrix"\n', "")],
                            "missing required field 'model.kind'"),
    "missing job field": (lambda t: ["run", job_file(t, '[estimate]\nrays = "grid:4"\n')],
                          "missing required field 'estimate.plant'"),
    "unknown plant": (lambda t: EST + ["--plant", "nope"], "unknown plant 'nope'; valid: admire, mimo2x5"),
    "unknown fault": (lambda t: EST + ["--fault", "melted"],
                      "unknown fault of plant 'mimo2x5': 'melted'; valid: none"),
    "unknown controller": (lambda t: EST + ["--controller", "pid"],
                           "--controller: got 'pid', expected one of fca, fca-terminal, standard, "
                           "standard-terminal, unconstrained, all, both"),
    "unknown controller in job": (
        lambda t: ["run", job_file(t, '[estimate]\nplant = "mimo2x5"\ncontrollers = ["pid"]\n')],
        "field 'estimate.controllers': got 'pid', expected one of fca, fca-terminal, standard, "
        "standard-terminal, unconstrained, all, both"),
    "dynamic scheme without rate limits": (
        lambda t: EST + ["--controller", "fca", "--controller", "dynamic-fca"],
        "dynamic-fca needs rate limits: fault 'none' of plant 'mimo2x5' has none"),
    "dynamic scheme without rate limits in job": (
        lambda t: ["run", job_file(t, '[estimate]\nplant = "mimo2x5"\n'
                                      'controllers = ["all", "dynamic-fca"]\n')],
        "dynamic-fca needs rate limits: fault 'none' of plant 'mimo2x5' has none"),
    "position-dependent plant to the estimator": (lambda t: EST + ["--plant", "planar_robot"],
                                                  "position-dependent effectiveness B(x)"),
    "unknown ray spec": (lambda t: EST + ["--rays", "cube:4"],
                         "unknown ray spec 'cube:4'; valid: grid:K, sphere:K"),
    "unknown job field": (lambda t: ["run", job_file(t, '[estimate]\nplant = "mimo2x5"\nrayz = "grid:4"\n')],
                          "unknown field(s) ['rayz'] in [estimate]; valid:"),
    "unknown job kind": (lambda t: ["run", job_file(t, '[estimat]\nplant = "mimo2x5"\n')],
                         "expected exactly one job table"),
    "inconsistent shapes": (
        lambda t: EST + ["--plant", plant_variant(t, "B = [[2.0, -0.5, -3.0, 1.0, 2.0],",
                                                  "B = [[2.0, -0.5, -3.0, 1.0, 2.0, 1.0],")],
        "field 'effectiveness.B': got [[2.0, -0.5, -3.0, 1.0, 2.0, 1.0], [0.5, 1.0, -2.0, -0.5, -1.0]], "
        "expected a numeric matrix with rows of equal length"),
    "effectiveness rows against virtual controls": (
        lambda t: EST + ["--plant", plant_variant(
            t, "[0.5, 1.0, -2.0, -0.5, -1.0]]", "[0.5, 1.0, -2.0, -0.5, -1.0], [1.0, 1.0, 1.0, 1.0, 1.0]]")],
        "field 'effectiveness.B': got 'shape (3, 5)', expected 2 rows (the virtual controls of the model)"),
    "limits of the wrong length": (
        lambda t: EST + ["--plant", plant_variant(t, "lo = [-1.0, -1.0, -1.0, -1.0, -1.0]",
                                                  "lo = [-1.0, -1.0]")],
        "field 'limits.lo': got 'shape (2,)', expected shape (5,)"),
    "non-finite number": (
        lambda t: EST + ["--plant", plant_variant(t, "pole = [[0.94, 0.95]", "pole = [[nan, 0.95]")],
        "field 'model.pole'"),
    "lower limit above upper": (
        lambda t: EST + ["--plant", plant_variant(t, "lo = [-0.5, -0.5, -0.5, -0.5, -0.5]",
                                                  "lo = [-0.5, 0.7, -0.5, -0.5, -0.5]")],
        "field 'faults.tighter.lo': got 0.7, expected lo <= hi for actuator 2"),
    "zero tolerance": (lambda t: EST[:-4] + ["--tol", "0", "--quiet"],
                       "tol: got 0.0, expected a relative tolerance"),
    "negative tolerance": (lambda t: EST + ["--tol", "-1e-3"], "tol: got -0.001"),
    "zero rays": (lambda t: EST + ["--rays", "grid:0"], "got 0 rays, expected a positive integer"),
    "negative rays": (lambda t: EST + ["--rays", "sphere:-3"], "got -3 rays, expected a positive integer"),
    "zero horizon": (lambda t: EST + ["--plant", plant_variant(t, "N = 10", "N = 0")],
                     "field 'controller.N': got 0, expected a positive integer horizon"),
    "zero horizon in job params": (
        lambda t: ["run", job_file(t, '[estimate]\nplant = "mimo2x5"\nrays = "grid:4"\n'
                                      '[estimate.params]\nN = 0\n')],
        "horizon N: got 0, expected a positive integer"),
    "unknown controller parameter": (lambda t: ["run", job_file(t, '[estimate]\nplant = "mimo2x5"\n'
                                                                   '[estimate.params]\nhorizon = 5\n')],
                                     "unknown controller parameter(s) ['horizon']"),
    "stuck index out of range": (
        lambda t: EST + ["--plant", plant_variant(t, "actuator = 2, position = 0.5",
                                                  "actuator = 6, position = 0.5")],
        "field 'faults.stuck.stuck.actuator': got 6, expected an actuator index in 1..5"),
    "too few healthy actuators": (lambda t: EST + ["--plant", plant_variant(
        t, "stuck = [{ actuator = 2, position = 0.5 }]",
        "stuck = [{ actuator = 1, position = 0.0 }, { actuator = 2, position = 0.0 }, "
        "{ actuator = 4, position = 0.0 }, { actuator = 5, position = 0.0 }]")],
        "expected stuck actuators leaving at least 2 independent healthy actuators"),
    "origin not admissible": (lambda t: EST + ["--fault", "stuck", "--plant", plant_variant(
        t, "actuator = 2, position = 0.5", "actuator = 3, position = 1.0")], "origin is not admissible"),
    "directions of the wrong width": (lambda t: EST + ["--directions", dirs_file(t, np.ones((3, 4)))],
                                      "directions of width 4, expected 14"),
    "directions holding a zero vector": (lambda t: EST + ["--directions", dirs_file(t, np.vstack([np.ones(14),
                                                                                                  np.zeros(14)]))],
                                         "row 2 is a zero vector"),
    "output path not writable": (lambda t: EST + ["--out", str(REPO / "README.md" / "x.parquet")],
                                 "cannot be written"),
    "output path is a folder": (lambda t: EST + ["--out", str(t)], "is a folder"),
    "foreign parquet to plot": (lambda t: ["plot", not_our_parquet(t)], "not a doa results file"),
    "non-parquet to plot": (lambda t: ["plot", not_parquet(t)], "not a Parquet file"),
    "missing results to plot": (lambda t: ["plot", str(t / "none.parquet")], "results file not found"),
    "bad --x0": (lambda t: ["simulate", "--x0", "1,nan"], "--x0: got '1,nan', expected finite numbers"),
    "start on a motor of the cable robot": (
        lambda t: ["simulate", "--plant", "planar_robot", "--y0", "0.5,0.5"],
        "the effectiveness B(x) of plant 'planar_robot' is undefined there"),
    # issue 13: numbers that would allocate absurd memory or never finish, and unsafe paths
    "negative seed": (lambda t: EST + ["--rays", "sphere:4", "--seed", "-1"],
                      "seed: got -1, expected an integer in 0.."),
    "ray count beyond int32": (lambda t: EST + ["--rays", "grid:99999999999999999999"],
                               "got 99999999999999999999 rays, expected at most 1073741824"),
    "ray count above the limit": (lambda t: EST + ["--rays", "grid:20000000"],
                                  "20000000 rays is above the limit of 100000; pass --force"),
    "absurd horizon in job params": (
        lambda t: ["run", job_file(t, '[estimate]\nplant = "mimo2x5"\nrays = "grid:4"\n'
                                      '[estimate.params]\nN = 100000\n')],
        "params.N: got horizon 100000, expected at most 1000"),
    "tolerance below float precision": (lambda t: EST + ["--tol", "1e-300"], "tol: got 1e-300"),
    "sweep of a million points": (
        lambda t: ["run", job_file(t, '[sweep]\nplant = "mimo2x5"\n[sweep.grid]\n'
                                      f'N = {list(range(1, 1001))}\nQ_scale = {[1.0] * 1000}\n')],
        "sweep of 1000000 points is above the limit of 1000; pass --force"),
    "job output outside its folder": (lambda t: ["run", job_file(t, '[estimate]\nplant = "mimo2x5"\n'
                                                                    'out = "../../../x.parquet"\n')],
                                      "field 'estimate.out': got '../../../x.parquet', which resolves to"),
    "job figures at an absolute path": (
        lambda t: ["run", job_file(t, '[estimate]\nplant = "mimo2x5"\n'
                                      'figures = "/tmp/doa-figures-elsewhere"\n')],
        "field 'estimate.figures': got '/tmp/doa-figures-elsewhere'"),
    "directions file that is not numbers": (
        lambda t: EST + ["--directions", text_file(t, "root:x:0:0:root:/root:/bin/bash\n")],
        "cannot read directions (row 1, column 1): expected comma-separated numbers"),
    "output is a text file": (lambda t: EST + ["--out", text_file(t, "precious notes\n", "notes.parquet")],
                              "refusing to replace"),
    # issue 21: disturbance sets, the true plant and the mismatch knobs
    "disturbance bounds of the wrong size": (
        lambda t: EST + ["--disturbance", "load", "--plant", plant_variant(t, "lo = [-0.4, -0.25]",
                                                                            "lo = [-0.4, -0.25, -0.1]")],
        "field 'disturbances.load.lo': got 'shape (3,)', expected shape (2,)"),
    "disturbance matrix of the wrong size": (
        lambda t: EST + ["--disturbance", "load", "--plant",
                         plant_variant(t, 'E = "Bv"', "E = [[1.0, 0.0]]")],
        "field 'disturbances.load.E': got [1, 2], expected a matrix of 14 rows (one per state) "
        "and q columns"),
    "disturbance matrix named wrongly": (
        lambda t: EST + ["--plant", plant_variant(t, 'E = "Bv"', 'E = "B"')],
        "field 'disturbances.load.E': got 'B', expected an n×q matrix or \"Bv\""),
    "disturbance lo above hi": (
        lambda t: EST + ["--disturbance", "load", "--plant", plant_variant(t, "lo = [-0.4, -0.25]",
                                                                            "lo = [-0.4, 0.5]")],
        "field 'disturbances.load.lo': got 0.5, expected lo <= hi for disturbance input 2 (hi = 0.25)"),
    "disturbance box without the origin": (
        lambda t: EST + ["--disturbance", "load", "--plant", plant_variant(t, "lo = [-0.4, -0.25]",
                                                                            "lo = [0.1, -0.25]")],
        "disturbances ['load']: the box must contain 0"),
    "unknown disturbance": (lambda t: EST + ["--disturbance", "gale"],
                            "unknown disturbance of plant 'mimo2x5': 'gale'; valid: load"),
    "unknown disturbance in job": (
        lambda t: ["run", job_file(t, '[estimate]\nplant = "mimo2x5"\nrays = "grid:4"\n'
                                      'disturbances = ["gale"]\n')],
        "unknown disturbance of plant 'mimo2x5': 'gale'; valid: load"),
    "negative disturbance scale": (lambda t: EST + ["--disturbance", "load", "--disturbance-scale", "-1"],
                                   "disturbance_scale: got -1.0, expected a finite number >= 0"),
    "true plant of other dimensions": (lambda t: EST + ["--true-plant", "admire"],
                                       "true_plant: 'admire' has n = 5, the design plant 'mimo2x5' 14: "
                                       "expected the same dimensions"),
    "unknown true plant": (lambda t: EST + ["--true-plant", "mimo2x6"], "unknown plant 'mimo2x6'"),
    "true plant without the fault": (lambda t: EST + ["--fault", "weak2", "--true-plant", plant_variant(
        t, "[faults.weak2]", "[faults.weak3]")], "true_plant: 'mimo2x5' has no fault 'weak2' "
                        "(the true condition of the design plant's fault); its faults: none, tighter, stuck, "
                        "weak, weak3"),
    "mismatch scale in a job": (
        lambda t: ["run", job_file(t, '[estimate]\nplant = "mimo2x5"\nrays = "grid:4"\nmismatch_A = -1.0\n')],
        "mismatch_A: got -1.0, expected a positive scale up to 10"),
    "stuck error on a fault without a stuck actuator": (
        lambda t: ["run", job_file(t, '[estimate]\nplant = "mimo2x5"\nrays = "grid:4"\nfaults = ["none"]\n'
                                      'stuck_error = -0.05\n')],
        "stuck_error: got -0.05, but fault 'none' of plant 'mimo2x5' has no stuck actuator"),
    "output is a foreign parquet": (lambda t: EST + ["--out", not_our_parquet(t)], "not a doa results file"),
    "output is not a regular file": (lambda t: EST + ["--out", fifo(t)],
                                     "is not a regular file; refusing to replace it"),
    "short results file to summarize": (lambda t: ["summarize", short_results(t)], "holds 3 of the 4 rows"),
    "inconsistent row to summarize": (lambda t: ["summarize", flipped_results(t)],
                                      "row 0 is inconsistent: r_lo > r_hi"),
}


# slow: the fast twin of [dynamic scheme without rate limits in job] is tests/cli/test_bad_input.py::
# test_bad_input[dynamic scheme without rate limits] (the same check and message, from the command line)
SLOW_CASES = {"dynamic scheme without rate limits in job"}


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if n in SLOW_CASES else n
                                  for n in CASES])
def test_bad_input(tmp_path, monkeypatch, name):
    monkeypatch.chdir(tmp_path)
    build, fragment = CASES[name]
    res = runner.invoke(app, build(tmp_path))
    out = res.output.strip()
    assert res.exit_code == 2, out
    assert "Traceback" not in out
    assert len(out.splitlines()) == 1, out
    assert out.startswith("doa: error:"), out
    assert fragment in out, out
    assert not (tmp_path / "results").exists() or not any((tmp_path / "results").rglob("*.parquet"))


def test_debug_shows_the_traceback(tmp_path):
    res = runner.invoke(app, ["--debug", "estimate", "--plant", "nope"])
    assert res.exit_code != 0 and res.exception is not None
