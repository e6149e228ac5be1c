"""The figure of a simulation file (doa.simulation.figures) against the file it draws.

Every line drawn must hold a column of the file, against its time column, labelled with the plant's names
and units from the file's metadata; limits are dashed, a stuck actuator is named so.
"""

from __future__ import annotations

import numpy as np
import pytest

from doa.plant.model import load_plant
from doa.simulation.figures import plot_simulation, write_simulation_figures
from doa.simulation.files import read_simulation, write_simulation
from doa.simulation.runs import SimulationSpec, simulate

from ..conftest import REPO

UNITS = 'output_units = ["m", "m"]\nactuator_units = ["N", "N", "N"]\nvirtual_units = ["N", "N"]\n'


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    """thrusters3 with its diagonal thruster stuck, standard MPC, 40 samples, with units declared."""
    tmp = tmp_path_factory.mktemp("simfig")
    text = (REPO / "plants" / "thrusters3.toml").read_text()
    f = tmp / "thrusters3u.toml"
    f.write_text(text.replace('output_names = ["x", "y"]\n', 'output_names = ["x", "y"]\n' + UNITS))
    plant = load_plant(f)
    spec = SimulationSpec(plant, "standard", "stuck", np.array([0.4, -0.2, 0.1, 0.0]), 40)
    path = write_simulation(simulate(spec), spec, tmp / "sim.parquet")
    return read_simulation(path), tmp


def _lines(ax):
    return {ln.get_label(): ln for ln in ax.get_lines()}


def test_every_line_holds_its_column(sim):
    import matplotlib.pyplot as plt

    df, _ = sim
    fig = plot_simulation(df)
    try:
        out, virt, act = fig.axes[:3]
        t = df.time_s.to_numpy()
        # (a) outputs, named and with units
        lines = _lines(out)
        assert set(lines) == {"x [m]", "y [m]"}
        for i, name in enumerate(("x [m]", "y [m]"), 1):
            np.testing.assert_array_equal(lines[name].get_xdata(), t)
            np.testing.assert_array_equal(lines[name].get_ydata(), df[f"y_{i}"].to_numpy())
        assert out.get_ylabel() == "(a) outputs [m]"
        # (b) desired (solid) and produced (dotted) virtual control
        lines = _lines(virt)
        for i in (1, 2):
            np.testing.assert_array_equal(lines[f"desired v{i} (v_d)"].get_ydata(), df[f"vd_{i}"].to_numpy())
            produced = lines[f"produced v{i} (B u)"]
            np.testing.assert_array_equal(produced.get_ydata(), df[f"v_{i}"].to_numpy())
            assert produced.get_linestyle() == ":"
        assert virt.get_ylabel() == "(b) virtual control [N]"
        # (c) actuators: names from the plant, the stuck one flagged; limits dashed
        lines = _lines(act)
        names = ["1: thruster_x [N]", "2: thruster_y [N]", "3: thruster_diag [N] (stuck)"]
        for i, name in enumerate(names, 1):
            np.testing.assert_array_equal(lines[name].get_ydata(), df[f"u_{i}"].to_numpy())
        stuck = df.lo_3.to_numpy()
        assert np.all(stuck == df.hi_3.to_numpy()) and np.all(df.u_3.to_numpy() == stuck)
        # actuators 1 and 2 share one limit trajectory (one grey pair), the stuck one has its own
        assert {"limits of 1, 2", "limits of 3"} <= set(lines)
        dashed = [ln for ln in act.get_lines() if ln.get_linestyle() == "--"]
        assert len(dashed) == 4
        drawn = {tuple(ln.get_ydata()) for ln in dashed}
        assert drawn == {tuple(df[c].to_numpy()) for c in ("lo_1", "hi_1", "lo_3", "hi_3")}
        assert act.get_xlabel() == "time [s]"
        assert out.get_title() == "thrusters3 / stuck / standard: 40 samples"
    finally:
        plt.close(fig)


def test_the_file_names_missing_plant_names_by_their_number(sim):
    import matplotlib.pyplot as plt

    df, _ = sim
    bare = df.copy()
    bare.attrs = {k: v for k, v in df.attrs.items() if k not in ("output_names", "actuator_names", "units")}
    fig = plot_simulation(bare, title="mine")
    try:
        assert set(_lines(fig.axes[0])) == {"y1", "y2"}
        assert {"1: u1", "2: u2", "3: u3 (stuck)"} <= set(_lines(fig.axes[2]))
        assert fig.axes[0].get_title() == "mine" and fig.axes[0].get_ylabel() == "(a) outputs"
    finally:
        plt.close(fig)


def test_write_simulation_figures_writes_png_and_svg(sim):
    df, tmp = sim
    assert [p.name for p in write_simulation_figures(df, tmp / "png", "sim")] == ["sim.png"]  # SVG on request
    paths = write_simulation_figures(df, tmp / "figs", "sim", svg=True)
    assert [p.name for p in paths] == ["sim.png", "sim.svg"]
    assert paths[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and b"<svg" in paths[1].read_bytes()[:400]
    assert b"thruster_diag" in paths[1].read_bytes()
