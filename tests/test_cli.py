"""The command line: help on every command, the plant JSON, a simulation, one-line errors with exit 2."""

import json

import pytest
from typer.testing import CliRunner

from doa.cli import app

runner = CliRunner()
COMMANDS = ["plants", "plant", "simulate", "estimate", "run", "plot", "summarize", "report", "bench", "margin"]


@pytest.mark.parametrize("cmd", COMMANDS)
def test_help_on_every_command(cmd):
    res = runner.invoke(app, [cmd, "--help"])
    assert res.exit_code == 0
    assert "Usage" in res.output


def test_plant_json_has_the_realization():
    res = runner.invoke(app, ["plant", "mimo2x5", "--json"])
    assert res.exit_code == 0
    data = json.loads(res.output)
    assert len(data["A"]) == 14 and len(data["Bv"][0]) == 2 and len(data["B"][0]) == 5
    assert data["state_names"][:4] == ["y11", "y12", "y21", "y22"]
    assert data["faults"]["stuck"]["stuck"] == [{"actuator": 2, "position": 0.5}]
    assert data["sampling_time"] == 1.0


def test_simulate_writes_a_trajectory(tmp_path):
    import pandas as pd

    out = tmp_path / "sim.parquet"
    res = runner.invoke(app, ["simulate", "--fault", "stuck", "--controller", "standard", "--steps", "50",
                              "--out", str(out)])
    assert res.exit_code == 0, res.output
    df = pd.read_parquet(out)
    assert len(df) == 50 and (df.u_2 == 0.5).all()  # actuator 2 (1-based, as in the plant file)


@pytest.mark.parametrize("args, message", [
    (["estimate", "--plant", "nope"], "unknown plant 'nope'; valid: admire, mimo2x5, planar_robot"),
    (["estimate", "--fault", "broken"], "unknown fault of plant 'mimo2x5': 'broken'; valid: none, stuck, tighter"),
    (["estimate", "--controller", "lqr"], "--controller: got 'lqr'"),
    (["estimate", "--rays", "cube:3"], "unknown ray spec 'cube:3'"),
    (["estimate", "--rays", "grid:0"], "expected a positive integer"),
    (["estimate", "--tol", "0"], "tol: got 0.0"),
    (["simulate", "--x0", "1,2"], "--x0: got 2 values, expected 14"),
])
def test_bad_input_is_one_line_and_exit_2(args, message):
    res = runner.invoke(app, args)
    assert res.exit_code == 2
    assert message in res.output
    assert "Traceback" not in res.output
    assert len(res.output.strip().splitlines()) == 1
