"""Files of ``doa simulate``: metadata round trip, 1-based columns checked against the plant, ``doa plot``."""

import json
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from doa.cli.app import app
from doa.core.errors import ResultsError
from doa.plant.model import load_plant
from doa.simulation.files import (
    _plant_units,
    is_simulation_file,
    named_columns,
    read_simulation,
    record_columns,
    write_simulation,
)
from doa.simulation.runs import SimulationSpec, cost_js, simulate

runner = CliRunner()


def _simulate_cli(tmp_path, *args):
    out = tmp_path / "runs" / "sim.parquet"
    res = runner.invoke(app, ["simulate", *args, "--out", str(out), "--no-figure"])
    assert res.exit_code == 0, res.output
    return out


def test_metadata_round_trip_through_the_cli(tmp_path):
    """The file's metadata equals what was simulated, read by read_simulation, pandas and pyarrow."""
    out = _simulate_cli(tmp_path, "--plant", "thrusters3", "--fault", "stuck", "--controller", "standard",
                        "--x0", "0.4,-0.2,0.1,0", "--steps", "40")
    plant = load_plant("thrusters3")
    rec = simulate(SimulationSpec(plant, "standard", "stuck", np.array([0.4, -0.2, 0.1, 0.0]), 40))
    expected = {"kind": "simulation", "plant": "thrusters3", "plant_hash": plant.content_hash,
                "fault": "stuck", "controller": "standard", "params": {}, "believed": "",
                "detection_delay": 0, "x0": [0.4, -0.2, 0.1, 0.0], "steps": 40, "samples": 40,
                "final_status": "solved", "Ts": 0.1, "enforce_rates": True,
                "events": [], "state_names": ["x", "y", "xdot", "ydot"], "output_names": ["x", "y"],
                "actuator_names": ["thruster_x", "thruster_y", "thruster_diag"]}
    df = read_simulation(out)
    for key, val in expected.items():
        assert df.attrs[key] == val, key
    np.testing.assert_allclose(df.attrs["x_final"], rec.attrs["x_final"], rtol=0, atol=1e-12)
    assert df.attrs["units"]["time_s"] == "s" and df.attrs["units"]["solve_us"] == "us"
    # a plain pandas read carries the same metadata; pyarrow sees the doa.* keys (JSON for lists)
    plain = pd.read_parquet(out)
    assert {k: plain.attrs[k] for k in expected} == expected
    raw = pq.read_schema(out).metadata
    assert raw[b"doa.kind"] == b"simulation" and json.loads(raw[b"doa.x0"]) == [0.4, -0.2, 0.1, 0.0]
    assert is_simulation_file(out)


def test_columns_are_one_based_and_obey_the_plant(tmp_path):
    """Columns u_1..u_m are the plant's actuators: v = B diag(k) u and x+ = A x + B_v v hold on them."""
    out = _simulate_cli(tmp_path, "--plant", "thrusters3", "--fault", "weak", "--controller", "fca",
                        "--y0", "0.6,-0.4", "--steps", "30")
    plant = load_plant("thrusters3")
    df = read_simulation(out)
    n, d, m = plant.n, plant.d, plant.m
    assert [c for c in df.columns if c.startswith("u_")] == ["u_1", "u_2", "u_3"]
    assert "u_0" not in df.columns and "x_0" not in df.columns
    u = df[[f"u_{i}" for i in range(1, m + 1)]].to_numpy()
    v = df[[f"v_{i}" for i in range(1, d + 1)]].to_numpy()
    x = df[[f"x_{i}" for i in range(1, n + 1)]].to_numpy()
    k = np.array([0.5, 1.0, 1.0])  # [faults.weak] effectiveness of plants/thrusters3.toml: actuator 1 at 0.5
    np.testing.assert_allclose(v, u @ (plant.B * k).T, atol=1e-12)
    np.testing.assert_allclose(x[1:], x[:-1] @ plant.A.T + v[:-1] @ plant.Bv.T, atol=1e-12)
    lo = df[[f"lo_{i}" for i in range(1, m + 1)]].to_numpy()
    hi = df[[f"hi_{i}" for i in range(1, m + 1)]].to_numpy()
    assert np.all(lo <= u + 1e-12) and np.all(u <= hi + 1e-12)


def test_stuck_actuator_is_its_plant_file_number(tmp_path):
    """The plant file's stuck actuator 2 is the column u_2 (and its limits lo_2 = hi_2)."""
    out = _simulate_cli(tmp_path, "--plant", "mimo2x5", "--fault", "stuck", "--controller", "standard",
                        "--steps", "20")
    df = read_simulation(out)  # plants/mimo2x5.toml: stuck = [{actuator = 2, position = 0.5}]
    assert (df.u_2 == 0.5).all() and (df.lo_2 == 0.5).all() and (df.hi_2 == 0.5).all()
    assert not (df.u_1 == 0.5).all()


def test_record_columns_and_named_columns(tmp_path):
    """The file renames back to the in-memory record exactly, and to the plant's names."""
    plant = load_plant("thrusters3")
    spec = SimulationSpec(plant, "fca", "stuck", np.array([0.3, 0.2, 0.0, 0.0]), 25)
    rec = simulate(spec)
    out = write_simulation(rec, spec, tmp_path / "s.parquet")
    df = read_simulation(out)
    back = record_columns(df)
    assert list(back.columns) == list(rec.columns)
    pd.testing.assert_frame_equal(back.reset_index(drop=True), rec.reset_index(drop=True), check_like=False)
    assert cost_js(back, plant) == cost_js(rec, plant)
    named = named_columns(df)
    for col in ("x_xdot", "y_x", "y_y", "u_thruster_diag", "ucmd_thruster_x", "lo_thruster_y", "v_1", "vd_2"):
        assert col in named.columns, col
    np.testing.assert_array_equal(named.u_thruster_diag, df.u_3)
    assert (named.u_thruster_diag == 0.3).all()  # [faults.stuck]: actuator 3 at 0.3


def test_named_columns_refuses_duplicate_names(tmp_path):
    """Two actuators of one name would make two columns of one name: refused."""
    plant = load_plant("thrusters3")
    spec = SimulationSpec(plant, "fca", "none", np.zeros(4), 3)
    df = read_simulation(write_simulation(simulate(spec), spec, tmp_path / "s.parquet"))
    df.attrs["actuator_names"] = ["a", "a", "b"]
    with pytest.raises(ResultsError, match="duplicate columns"):
        named_columns(df)


def test_reference_belief_and_array_parameters_are_stored(tmp_path):
    """A reference becomes w_* columns; a matrix parameter a nested list; the belief and delay are kept."""
    plant = load_plant("mimo2x5")
    steps = 15
    ref = np.column_stack([np.linspace(0, 0.1, steps + 20), np.zeros(steps + 20)])
    W_p = np.diag([1.0, 2.0, 1.0, 1.0, 1.0])
    spec = SimulationSpec(plant, "fca", "stuck", np.zeros(plant.n), steps, reference=ref, params={"W_p": W_p},
                          believed="none", detection_delay=3)
    df = read_simulation(write_simulation(simulate(spec), spec, tmp_path / "r.parquet"))
    np.testing.assert_array_equal(df.w_1, ref[df.t, 0])
    assert df.attrs["params"]["W_p"] == W_p.tolist()
    assert df.attrs["fault"] == "stuck" and df.attrs["believed"] == "none"
    assert df.attrs["detection_delay"] == 3
    assert (df.u_2 == 0.5).all()  # the true condition: actuator 2 stuck, whatever the controller believes


def test_units_come_from_the_plant_when_declared():
    """Declared signal units land on their 1-based columns; undeclared ones are absent."""
    fake = SimpleNamespace(n=1, k=2, m=2, output_units=("m", "rad"), actuator_units=("N", ""))
    units = _plant_units(fake)
    assert units["y_1"] == "m" and units["y_2"] == "rad" and units["u_1"] == "N" and units["lo_1"] == "N"
    assert "u_2" not in units and "x_1" not in units and units["time_s"] == "s"


def test_plot_draws_a_simulate_file_beside_it(tmp_path, monkeypatch):
    """`doa plot` writes <stem>.png beside a simulate file (and .svg with --svg), labelled from the plant."""
    monkeypatch.chdir(tmp_path)
    out = _simulate_cli(tmp_path, "--plant", "thrusters3", "--fault", "stuck", "--steps", "30")
    res = runner.invoke(app, ["plot", str(out)])
    assert res.exit_code == 0, res.output
    png, svg = out.with_suffix(".png"), out.with_suffix(".svg")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and not svg.exists()
    res = runner.invoke(app, ["plot", str(out), "--svg"])
    assert res.exit_code == 0 and svg.stat().st_size > 1000
    assert f"wrote {png}" in res.output
    assert not (tmp_path / "reports").exists()
    text = svg.read_text()
    for name in ("thruster_x", "thruster_diag (stuck)", "desired v1", "produced v2", "time [s]"):
        assert name in text, name


def test_simulate_writes_its_figure_by_default(tmp_path):
    """`doa simulate` writes its figure beside the Parquet unless --no-figure."""
    out = tmp_path / "a" / "traj.parquet"
    res = runner.invoke(app, ["simulate", "--plant", "thrusters3", "--steps", "10", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "a" / "traj.png").stat().st_size > 0 and not (tmp_path / "a" / "traj.svg").exists()


def test_plot_refuses_a_file_without_metadata(tmp_path):
    """A Parquet without doa metadata (an old simulate file) is one error line, exit 2."""
    bare = tmp_path / "bare.parquet"
    pd.DataFrame({"t": [0, 1], "u_0": [0.0, 1.0]}).to_parquet(bare)
    res = runner.invoke(app, ["plot", str(bare)])
    assert res.exit_code == 2 and "not a doa results file" in res.output


def test_read_simulation_refuses_other_files(tmp_path):
    """read_simulation names the file it refuses."""
    bare = tmp_path / "bare.parquet"
    pd.DataFrame({"t": [0]}).to_parquet(bare)
    with pytest.raises(ResultsError, match="not a doa simulation file"):
        read_simulation(bare)
    with pytest.raises(ResultsError, match="not found"):
        read_simulation(tmp_path / "missing.parquet")


def test_readme_documents_the_schema_and_metadata():
    """The README's simulation-file table and metadata list name exactly what the writer writes."""
    import re

    from doa.simulation.files import simulation_metadata, simulation_schema

    from ..conftest import REPO

    readme = (REPO / "README.md").read_text()
    section = readme[readme.index("### Simulation files"):readme.index("## Job files")]
    cells = "".join(line.split("|")[1] for line in section.splitlines() if line.startswith("| `"))
    documented = {re.sub(r"_1$", "", chunk.split()[0]) for chunk in re.findall(r"`([^`]+)`", cells)}
    written = {re.sub(r"_\d+$", "", c) for c in simulation_schema(2, 2, 2, 3).names}
    assert documented == written
    plant = load_plant("thrusters3")
    spec = SimulationSpec(plant, "fca", "none", np.zeros(4), 2)
    keys = set(simulation_metadata(spec, simulate(spec))) - {"schema", "version"}
    listed = section[section.index("Parquet schema):"):section.index("(file column")]
    assert {chunk.split()[0] for chunk in re.findall(r"`([^`]+)`", listed)} - {"doa.*"} == keys
