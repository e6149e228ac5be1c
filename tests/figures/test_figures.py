"""Figures and their data: plant units, hull areas, homogeneity, the matched weight, the drawings."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pandas as pd
import pytest

from doa.core.errors import PlantError
from doa.figures.domain import FIGSIZE, axis_label, display_unit, plot_doa, pyplot, write_figures
from doa.plant.model import load_plant
from doa.results.projection import homogeneity, hull_area, lq_equivalent_Rv, projection_areas, slice_areas

from ..conftest import REPO


def test_plant_units_are_read_and_checked(tmp_path):
    adm = load_plant("admire")
    assert adm.output_units == ("rad/s",) * 3 and adm.actuator_units == ("rad",) * 4
    assert load_plant("mimo2x5").output_units == ()  # optional: dimensionless outputs give none
    text = (
        (REPO / "plants" / "planar_robot.toml")
        .read_text()
        .replace('output_units = ["m", "m"]', 'output_units = ["m"]')
    )
    (tmp_path / "bad.toml").write_text(text)
    with pytest.raises(PlantError, match=r"field 'output_units': got '1 units', expected 2 units"):
        load_plant(tmp_path / "bad.toml")


def test_radians_are_drawn_in_degrees():
    assert display_unit("rad/s") == ("deg/s", 180 / math.pi)
    assert display_unit("m") == ("m", 1.0) and display_unit("") == ("", 1.0)
    assert axis_label("p", "rad/s") == "p [deg/s]" and axis_label("y1", "") == "y1"


def test_lq_equivalent_weight_is_the_least_norm_actuator_cost(mimo):
    rng = np.random.default_rng(0)
    R_u = np.diag(rng.uniform(0.5, 2.0, mimo.m))
    Rv = lq_equivalent_Rv(mimo.B, R_u)
    for v in rng.normal(size=(5, mimo.d)):
        # independent: the KKT system of min u'R_u u s.t. B u = v
        K = np.block([[2 * R_u, mimo.B.T], [mimo.B, np.zeros((mimo.d, mimo.d))]])
        u = np.linalg.solve(K, np.concatenate([np.zeros(mimo.m), v]))[: mimo.m]
        assert v @ Rv @ v == pytest.approx(u @ R_u @ u, rel=1e-12)


@pytest.mark.parametrize("job", ["figs10-12-slice-matched", "figs10-12-projection-matched"])
def test_matched_jobs_carry_the_lq_weight_of_the_plant(mimo, job):
    table = tomllib.loads((REPO / "jobs" / f"{job}.toml").read_text())["estimate"]
    assert table["controllers"] == ["fca"] and table["plant"] == "mimo2x5"
    np.testing.assert_allclose(table["params"]["R"], lq_equivalent_Rv(mimo.B, mimo.defaults.R_u), rtol=1e-15)


def test_hull_area_of_known_sets():
    square = np.array([[0, 0], [2, 0], [2, 2], [0, 2], [1, 1], [0.5, 1.5]])
    assert hull_area(square) == pytest.approx(4.0)
    assert hull_area(np.array([[0, 0], [1, 1], [2, 2]])) == 0.0  # collinear
    assert hull_area(np.array([[0, 0], [1, 1]])) == 0.0


def _est(r_none, r_tight, theta=None, capped=(), controller="fca"):
    """Return a synthetic estimate: rays at angles ``theta`` (grid) with radii per fault; y = r (cos, sin)."""
    K = len(r_none)
    theta = np.linspace(0, 2 * np.pi, K, endpoint=False) if theta is None else theta
    rows = []
    for fault, rr in (("none", r_none), ("tighter", r_tight)):
        for i, (t, r) in enumerate(zip(theta, rr, strict=True)):
            rows.append(
                {
                    "plant": "mimo2x5",
                    "fault": fault,
                    "controller": controller,
                    "ray": i,
                    "theta": t,
                    "r_lo": r,
                    "r_hi": r,
                    "r_ncr": 2 * r,
                    "status": "capped" if i in capped else "ok",
                    "y_0": r * np.cos(t),
                    "y_1": r * np.sin(t),
                    "yncr_0": 2 * r * np.cos(t),
                    "yncr_1": 2 * r * np.sin(t),
                }
            )
    return pd.DataFrame(rows)


def test_tighter_homogeneity_check_reads_the_radii():
    r = np.array([1.0, 2.0, 1.5, 3.0, 2.5, 1.2])
    h = homogeneity(_est(r, r / 2)).iloc[0]
    assert h.median_ratio == pytest.approx(0.5) and h.max_rel_dev == pytest.approx(0.0, abs=1e-15)
    assert h.area_ratio == pytest.approx(0.25)
    h = homogeneity(_est(r, r * np.array([0.5, 0.5, 0.6, 0.5, 0.5, 0.5]))).iloc[0]
    assert h.max_rel_dev == pytest.approx(0.2) and h.area_ratio > 0.25  # a broken scaling is seen


def test_capped_rays_make_areas_lower_bounds():
    r = np.array([1.0, 1.0, 1.0, 1e6, 1.0, 1.0, 1.0, 1.0])
    df = _est(r, r / 2, capped={3})
    sa = slice_areas(df).set_index("fault").loc["none"]
    assert sa.capped == 1 and sa.area > 1e5 and sa.area_uncapped < 4  # the capped ray dominates the area
    sph = df.assign(theta=np.nan)
    pa = projection_areas(sph).set_index("fault").loc["none"]
    assert pa.hull_area_lower_bound and pa.hull_area > pa.hull_area_bounded > 0


def test_doa_figure_frames_the_domain_and_draws_capped_rays_as_arrows(mimo):
    r = np.array([1.0, 1.2, 1.1, 1e6, 1.3, 1.0, 0.9, 1.1])
    r2 = np.array([0.9, 1.1, 1.0, 1.2, 1.2, 0.9, 0.8, 1.0])
    df = pd.concat([_est(r, r / 2, capped={3}), _est(r2, r2 / 2, controller="standard")])
    fig = plot_doa(df, "none", plant=mimo)
    ax = fig.axes[0]
    assert ax.get_xlim()[1] < 3 and ax.get_ylim()[1] < 3  # framed on the bounded rays, not on r_cap
    arrows = [t for t in ax.texts if getattr(t, "arrow_patch", None) is not None]
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert len(arrows) == 1 and any("1 capped rays, no divergence up to r ≥ 1e+06" in t for t in legend)
    assert not [t for t in ax.texts if t.get_text().startswith("r ≥")]  # no labels on the axes to collide
    leg = ax.get_legend()
    fig.canvas.draw()
    box = leg.get_window_extent().transformed(ax.transAxes.inverted())
    assert box.x0 > 1.0  # the legend is outside the data
    assert ax.get_xlabel() == "y1" and ax.get_ylabel() == "y2"
    pyplot().close(fig)


def _legend(fig):
    return [t.get_text() for t in fig.axes[0].get_legend().get_texts()]


def test_uncertified_rays_are_marked_and_counted(mimo):
    r = np.linspace(0.8, 1.2, 8)
    a = _est(r, r).assign(status="undecided")
    b = _est(r, r, controller="standard")
    b.loc[b.ray == 2, "status"] = "orbit_heuristic"
    b.loc[b.ray == 5, "status"] = "ok_simulated"
    fig = plot_doa(pd.concat([a, b]), "none", plant=mimo)
    legend = _legend(fig)
    assert any("FCA-MPC: 8 of 8 rays undecided" in t for t in legend)
    assert any("standard MPC: 1 of 8 rays orbit heuristic" in t for t in legend)
    assert any("standard MPC: 1 of 8 rays simulated convergence only" in t for t in legend)
    assert any(t.startswith("FCA-MPC slice through r_lo (no certified ray)") for t in legend)
    assert any(t.startswith("standard MPC slice boundary") for t in legend)
    pyplot().close(fig)


def test_all_capped_arrows_stay_inside_the_axes_and_the_legend_has_no_nan(mimo):
    r = np.full(8, 1e6)
    df = pd.concat([_est(r, r, capped=set(range(8))),
                    _est(r, r, capped=set(range(8)), controller="standard")])
    df = df[df.fault == "none"]
    areas = {row.controller: row._asdict() for row in slice_areas(df).itertuples(index=False)}
    fig = plot_doa(df, "none", plant=mimo, areas=areas)
    ax = fig.axes[0]
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    arrows = [t for t in ax.texts if getattr(t, "arrow_patch", None) is not None]
    assert len(arrows) == 16
    tips = {(round(a.xy[0], 3), round(a.xy[1], 3)) for a in arrows}
    assert len(tips) == 16  # the two controllers' arrows do not sit on each other
    for a in arrows:
        for x, y in (a.xy, a.xyann):
            assert x0 <= x <= x1 and y0 <= y <= y1
    legend = _legend(fig)
    assert not any("nan" in t for t in legend) and any("every ray capped" in t for t in legend)
    pyplot().close(fig)


def test_an_estimate_without_equilibrium_says_so(mimo):
    df = _est(np.zeros(8), np.zeros(8)).assign(status="no_equilibrium")
    fig = plot_doa(df, "none", plant=mimo)
    texts = [t.get_text() for t in fig.axes[0].texts]
    assert any("no equilibrium at the origin: the domain is empty" in t for t in texts)
    assert not fig.axes[0].lines[0].get_xdata().size  # only the legend entry, no dot at the origin
    pyplot().close(fig)


def test_legend_areas_are_in_the_units_of_the_axes():
    from types import SimpleNamespace

    plant = SimpleNamespace(output_units=("rad/s", "rad/s"), output_names=("p", "q"))
    r = np.ones(16)
    df = _est(r, r)[lambda d: d.fault == "none"]
    areas = {row.controller: row._asdict() for row in slice_areas(df).itertuples(index=False)}
    fig = plot_doa(df, "none", plant=plant, areas=areas)
    stored = areas["fca"]["area"]  # about pi in rad²/s²
    shown = float(next(t for t in _legend(fig) if "slice boundary" in t).split("area ")[1].rstrip(")"))
    assert shown == pytest.approx(stored * (180 / math.pi) ** 2, rel=1e-2)
    assert fig.axes[0].get_xlabel() == "p [deg/s]"
    pyplot().close(fig)


def test_figures_have_a_fixed_layout_and_svg_only_on_request(mimo, tmp_path):
    r = np.linspace(0.8, 1.2, 8)
    df = _est(r, r)
    df.attrs["path"] = str(tmp_path / "e.parquet")
    names = {p.name for p in write_figures(df, tmp_path, plant=mimo)}
    assert names == {"doa-e-none.png", "doa-e-tighter.png", "doa-e-summary.md"}
    png = (tmp_path / "doa-e-none.png").read_bytes()
    w, h = int.from_bytes(png[16:20], "big"), int.from_bytes(png[20:24], "big")
    assert (w, h) == (round(FIGSIZE[0] * 130), round(FIGSIZE[1] * 130))  # the figure's size: no tight crop
    names = {p.name for p in write_figures(df, tmp_path, plant=mimo, svg=True)}
    assert "doa-e-none.svg" in names


def test_scenario_figure_states_units_events_and_verdict(tmp_path):
    from doa.simulation.scenario_figures import plot_method, verdict, workspace_exit
    from doa.simulation.scenarios import read_scenario, run_scenario

    text = (REPO / "jobs" / "example1-admire.toml").read_text().replace('"../results/', '"results/')
    from ..conftest import EXAMPLE1_IN_3S

    for a, b in (("duration_s = 75.0", "duration_s = 3.0"), *EXAMPLE1_IN_3S):
        text = text.replace(a, b)
    (tmp_path / "e1.toml").write_text(text)
    sc = read_scenario(tmp_path / "e1.toml")
    df = run_scenario(sc)
    fig = plot_method(df, sc, "fca")
    a, b, c, d = fig.axes[:4]
    assert "[deg/s]" in a.get_ylabel() and "[deg/s²]" in b.get_ylabel() and "[deg]" in d.get_ylabel()
    assert c.get_yscale() == "log" and d.get_xlabel() == "time [s]"
    assert {"tighter", "stick u2"} <= {t.get_text().split(" + ")[-1] for t in a.texts}
    assert any("stuck at" in t.get_text() for t in d.get_legend().get_texts())
    assert verdict(df, sc, "fca") in a.get_title(loc="left")
    assert workspace_exit(df[df.method == "fca"], sc) is None  # no workspace for ADMIRE
    pyplot().close(fig)


def test_a_run_leaving_the_workspace_is_marked_failed():
    from doa.simulation.scenario_figures import workspace_exit
    from doa.simulation.scenarios import read_scenario

    sc = read_scenario(REPO / "jobs" / "example2-robot.toml")
    t = np.arange(10) * sc.plant.Ts
    x = np.linspace(0, 0.8, 10)  # crosses x = 0.5 between samples 6 (0.533) and 5 (0.444)
    rec = pd.DataFrame({"time_s": t, "x_0": x, "x_1": np.zeros(10), "x_2": 0.0, "x_3": 0.0})
    assert workspace_exit(rec, sc) == pytest.approx(t[6])
