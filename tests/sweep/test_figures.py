"""Figures of a sweep (doa.sweep.figures) against the summary they draw.

Each line must hold one (controller, fault) row group of the summary table against the swept parameter, be
labelled with the controller's registry label, and its panel with the metric's column; bands are drawn
between their columns, log axes are labelled in plain numbers.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest

from doa.controllers import LABELS
from doa.results.metrics import summarize
from doa.sweep.figures import PANELS, plot_sweep, sweep_stem, write_sweep_figures
from doa.sweep.sweeps import run_sweep, sweep_from_table


@pytest.fixture(scope="module")
def sweep_rows(tmp_path_factory):
    """A real sweep: the scalar anti-stable plant, horizons 2, 4, 8, faults none and stuck, rays +1 and -1."""
    from ..conftest import SCALAR_PLANT

    tmp = tmp_path_factory.mktemp("sweepfig")
    plant = tmp / "scalar.toml"
    plant.write_text(SCALAR_PLANT.format(lam=1.5, N=5, Q=10.0))
    (tmp / "dirs.csv").write_text("1\n-1\n")
    table = {"plant": str(plant), "faults": ["none", "stuck"], "directions": str(tmp / "dirs.csv"),
             "tol": 1e-3,
             "jobs": 1, "out": str(tmp / "sweep.parquet"), "grid": {"N": [2, 4, 8]}}
    return run_sweep(sweep_from_table(table, tmp / "job.toml")[0]), tmp


def _panel(fig, column):
    return next(ax for ax in fig.axes if ax.get_ylabel() == column)


def test_lines_hold_the_summary_and_are_labelled_from_the_registry(sweep_rows):
    df, _ = sweep_rows
    table = summarize(df, df.attrs.get("infeasible"))
    table.attrs["params"] = ["N"]
    fig = plot_sweep(table, "N", title="scalar")
    try:
        drawn = [p for p in PANELS if p[0] in table and table[p[0]].notna().any()]
        assert [ax.get_ylabel() for ax in fig.axes if ax.axison] == [p[0] for p in drawn]
        for col, _, name, _ in drawn:
            ax = _panel(fig, col)
            assert ax.get_title() == name and ax.get_xlabel() == "N"
            lines = {ln.get_label(): ln for ln in ax.get_lines() if not ln.get_label().startswith("_")}
            groups = table[table[col].notna()].groupby(["controller", "fault"])
            assert len(lines) == groups.ngroups > 0
            for (ctl, fault), rows in groups:
                ln = lines[f"{LABELS[ctl]}, fault {fault}"]
                rows = rows.sort_values("N")
                np.testing.assert_array_equal(ln.get_xdata(), rows.N.to_numpy(float))
                np.testing.assert_array_equal(ln.get_ydata(), rows[col].to_numpy(float))
        assert fig._suptitle.get_text() == "scalar"
    finally:
        plt.close(fig)


def test_write_sweep_figures_names_its_files_after_the_results(sweep_rows):
    df, tmp = sweep_rows
    assert [p.name for p in write_sweep_figures(df, tmp / "png")] == ["sweep-vs-N.png", "sweep-summary.md"]
    paths = write_sweep_figures(df, tmp / "figs", svg=True)  # SVG on request
    stem = sweep_stem(df.attrs["path"])
    assert stem == "sweep"
    assert [p.name for p in paths] == ["sweep-vs-N.png", "sweep-vs-N.svg", "sweep-summary.md"]
    summary = paths[-1].read_text()
    assert "mean_r_over_ncr" in summary and summary.count("\n") >= 13  # header, rule, 12 (N, fault, ctl) rows


def test_bands_gaps_categories_and_log_ticks():
    """A hand-made summary: the band is filled between its columns, a NaN point is a gap, text values are
    categories, log ticks are plain numbers."""
    table = pd.DataFrame({
        "believed": ["none", "weak", "stuck"] * 2, "fault": ["stuck"] * 6,
        "controller": ["fca"] * 3 + ["standard"] * 3, "rays": [8] * 6,
        "vol_over_ncr": [0.5, np.nan, 0.25, 60.0, 30.0, 20.0],
        "vol_over_ncr_lo": [0.4, np.nan, 0.2, 50.0, 25.0, 15.0],
        "vol_over_ncr_hi": [0.6, np.nan, 0.3, 70.0, 35.0, 25.0],
    })
    table.attrs["params"] = ["believed"]
    fig = plot_sweep(table, "believed")
    try:
        ax = _panel(fig, "vol_over_ncr")
        lines = {ln.get_label(): ln for ln in ax.get_lines()}
        fca, std = lines[f"{LABELS['fca']}, fault stuck"], lines[f"{LABELS['standard']}, fault stuck"]
        np.testing.assert_array_equal(fca.get_xdata(), [0.0, 1.0, 2.0])  # in the order first seen
        np.testing.assert_array_equal(fca.get_ydata(), [0.5, np.nan, 0.25])
        np.testing.assert_array_equal(std.get_ydata(), [60.0, 30.0, 20.0])
        assert [t.get_text() for t in ax.get_xticklabels()] == ["none", "weak", "stuck"]
        assert fca.get_linestyle() != std.get_linestyle() and fca.get_marker() != std.get_marker()
        bands = ax.collections
        assert len(bands) == 2
        top = bands[1].get_paths()[0].vertices[:, 1]
        assert np.isclose(top.max(), 70.0) and np.isclose(top.min(), 15.0)
        assert ax.get_yscale() == "log"
        fmt = ax.yaxis.get_major_formatter()
        assert fmt(60.0, 0) == "60" and fmt(0.5, 0) == "0.5"
        minor = ax.yaxis.get_minor_formatter()
        assert minor(20.0, 0) == "20" and minor(30.0, 0) == ""
    finally:
        plt.close(fig)
