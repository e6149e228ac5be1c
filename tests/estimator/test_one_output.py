"""A plant with a single output: the estimate runs and says why it draws no output-plane figure."""

from __future__ import annotations

from typer.testing import CliRunner

from doa.cli.app import app

PLANT = """
name = "one_output"
description = "2-state plant with an anti-stable mode, one output, 3 actuators"
sampling_time = 0.1
[model]
kind = "discrete_state_space"
A = [[1.05, 0.1], [0.0, 0.9]]
Bv = [[0.1, 0.0], [0.0, 0.1]]
C = [[1.0, 0.0]]
[effectiveness]
kind = "constant"
B = [[1.0, 0.0, 0.5], [0.0, 1.0, 0.5]]
[limits]
lo = [-1.0, -1.0, -1.0]
hi = [1.0, 1.0, 1.0]
[faults.none]
description = "nominal"
"""


def test_single_output_plant_estimates_with_a_note_and_plot_refuses_in_one_line(tmp_path):
    plant = tmp_path / "one.toml"
    plant.write_text(PLANT)
    out = tmp_path / "one.parquet"
    res = CliRunner().invoke(app, ["estimate", "--plant", str(plant), "--rays", "sphere:4", "--jobs", "1",
                                   "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "no output-plane figure" in res.output and out.is_file()
    assert not list(tmp_path.glob("*.png"))
    res = CliRunner().invoke(app, ["plot", str(out)])
    assert res.exit_code == 2 and res.output.count("\n") == 1 and "one output" in res.output
