"""The command line: help on every command, the plant JSON, a simulation, one-line errors with exit 2."""

import json

import pytest
from typer.testing import CliRunner

from doa.cli.app import app

runner = CliRunner()
COMMANDS = ["plants", "plant", "simulate", "estimate", "run", "plot", "summarize", "report", "bench",
            "margin"]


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
                              "--no-figure", "--out", str(out)])
    assert res.exit_code == 0, res.output
    df = pd.read_parquet(out)
    assert len(df) == 50 and (df.u_2 == 0.5).all()  # actuator 2 (1-based, as in the plant file)


@pytest.mark.parametrize("args, message", [
    (["estimate", "--plant", "nope"], "unknown plant 'nope'; valid: admire, mimo2x5, planar_robot"),
    (["estimate", "--fault", "broken"],
     "unknown fault of plant 'mimo2x5': 'broken'; valid: none, stuck, tighter"),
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


def _tiny_estimate(tmp_path, *extra):
    return runner.invoke(app, ["estimate", "--fault", "stuck", "--controller", "fca", "--rays", "grid:4",
                               "--tol", "0.1", "--jobs", "1", "--no-figure", "--out",
                               str(tmp_path / "r.parquet"),
                               *extra])


def test_estimate_json_for_scripts(tmp_path):
    res = _tiny_estimate(tmp_path, "--json")
    assert res.exit_code == 0, res.output
    data = json.loads(res.output)  # nothing but the JSON on stdout
    assert data["path"] == str(tmp_path / "r.parquet") and data["rows"] == 4 and data["computed"] == 4
    assert data["summary"][0]["controller"] == "fca" and data["summary"][0]["rays"] == 4
    again = json.loads(_tiny_estimate(tmp_path, "--json").output)
    assert again["computed"] == 0 and again["config_hash"] == data["config_hash"]


def test_summarize_json_and_table(tmp_path):
    assert _tiny_estimate(tmp_path, "--quiet").exit_code == 0
    res = runner.invoke(app, ["summarize", str(tmp_path / "r.parquet"), "--json"])
    assert res.exit_code == 0, res.output
    recs = json.loads(res.output)
    assert recs[0]["controller"] == "fca" and recs[0]["rays"] == 4
    res = runner.invoke(app, ["summarize", str(tmp_path / "r.parquet")])  # not a terminal: Markdown
    assert res.output.startswith("| fault | controller |")


def test_the_summary_on_a_terminal_is_a_rich_table_within_100_columns(tmp_path, capsys):
    import re

    from doa.cli.app import print_table
    from doa.results.metrics import summarize_file
    from doa.results.tables import markdown_table

    assert _tiny_estimate(tmp_path, "--quiet").exit_code == 0
    table = summarize_file(tmp_path / "r.parquet")
    assert max(len(ln) for ln in markdown_table(table).splitlines()) > 100  # what it replaces on a terminal
    print_table(table, terminal=True)
    plain = [re.sub(r"\x1b\[[0-9;]*m", "", ln) for ln in capsys.readouterr().out.splitlines()]
    assert plain and max(len(ln) for ln in plain) <= 100
    assert plain[0].startswith("┏") and sum(ln.startswith("┏") for ln in plain) >= 2  # folded into blocks
    assert sum("fca" in ln for ln in plain) == sum(ln.startswith("┏") for ln in plain)  # keys in each block
    for col in table.columns:  # every column is shown, under its own name
        assert any(str(col) in ln for ln in plain), col


def test_progress_names_what_it_counts_with_elapsed_and_eta(tmp_path):
    res = _tiny_estimate(tmp_path)
    assert res.exit_code == 0, res.output
    assert "searches (rays × controllers × faults): 4/4 (" in res.output and "s elapsed" in res.output
