"""The figure marks of doa.figures.marks against geometry and counts known by construction."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from doa.figures.marks import (  # noqa: E402
    NO_DOMAIN,
    UNCERTIFIED,
    area_text,
    capped_arrows,
    no_domain,
    to_edge,
    uncertified,
)


def test_to_edge_moves_outside_points_along_their_ray_onto_the_frame():
    ext = np.array([2.0, 1.0])
    p = np.array([[1.0, 0.5], [4.0, 0.0], [3.0, 3.0], [-8.0, 2.0]])
    e = to_edge(p, ext)
    np.testing.assert_array_equal(e[0], p[0])  # inside: unchanged
    np.testing.assert_allclose(e[1], [2.0, 0.0])
    np.testing.assert_allclose(e[2], [1.0, 1.0])  # the y edge is hit first
    np.testing.assert_allclose(e[3], [-2.0, 0.5])
    # every moved point is on the frame and on its own ray
    for q, r in zip(e[1:], p[1:], strict=True):
        assert np.max(np.abs(q / ext)) == pytest.approx(1.0)
        assert q[0] * r[1] - q[1] * r[0] == pytest.approx(0.0, abs=1e-12) and q @ r > 0


def test_uncertified_rays_get_one_legend_entry_per_status_with_their_count():
    st = ["ok", "undecided", "undecided", "orbit_heuristic", "ok", "ok_simulated"]
    part = pd.DataFrame({"status": st})
    pts = np.arange(12, dtype=float).reshape(6, 2)
    fig, ax = plt.subplots()
    try:
        uncertified(ax, part, pts, "tab:blue", "FCA-MPC")
        lines = {ln.get_label(): ln for ln in ax.get_lines()}
        assert len(lines) == 3  # ok rays are not marked here
        und = lines[f"FCA-MPC: 2 of 6 rays {UNCERTIFIED['undecided'][1]}"]
        np.testing.assert_array_equal(und.get_xdata(), pts[[1, 2], 0])
        np.testing.assert_array_equal(und.get_ydata(), pts[[1, 2], 1])
        assert und.get_marker() == UNCERTIFIED["undecided"][0] and und.get_markerfacecolor() == "none"
        assert f"FCA-MPC: 1 of 6 rays {UNCERTIFIED['orbit_heuristic'][1]}" in lines
        assert f"FCA-MPC: 1 of 6 rays {UNCERTIFIED['ok_simulated'][1]}" in lines
    finally:
        plt.close(fig)


def test_capped_arrows_stay_inside_the_axes_and_name_the_smallest_bound():
    ext = np.array([10.0, 5.0])
    pts = np.array([[1e6, 0.0], [0.0, -3e5], [np.inf, 0.0]])  # the last one is not drawn
    fig, ax = plt.subplots()
    try:
        capped_arrows(ax, pts, [1e6, 3e5, 7e5], ext, "tab:red", "standard MPC")
        arrows = [c for c in ax.get_children() if isinstance(c, matplotlib.text.Annotation)]
        assert len(arrows) == 2
        for a in arrows:
            tip, tail = np.asarray(a.xy), np.asarray(a.xyann)
            assert np.all(np.abs(tip / ext) <= 1.0) and np.all(np.abs(tail / ext) <= 1.0)
            assert np.linalg.norm(tip) > np.linalg.norm(tail)  # pointing outwards
        (legend,) = ax.get_lines()
        assert legend.get_label() == "standard MPC: 2 capped rays, no divergence up to r ≥ 3e+05"
    finally:
        plt.close(fig)


def test_area_text_in_display_units_and_lower_bounds():
    assert area_text(2.0, False, None, factor=10.0) == "area 20"
    assert area_text(2.0, True, 0.5, factor=10.0) == "area ≥ 20, 5 without capped rays"
    assert area_text(2.0, True, float("nan")) == "area ≥ 2, every ray capped"
    assert area_text(float("inf"), False, None) == "area –"


def test_no_domain_writes_why_only_when_every_ray_has_no_domain():
    fig, ax = plt.subplots()
    try:
        assert not no_domain(ax, pd.DataFrame({"status": ["ok", "no_equilibrium"]}), "k", "FCA-MPC", 0)
        assert not ax.texts
        assert no_domain(ax, pd.DataFrame({"status": ["no_equilibrium"] * 4}), "k", "FCA-MPC", 0)
        assert [t.get_text() for t in ax.texts] == [f"FCA-MPC: {NO_DOMAIN['no_equilibrium']}"]
        assert [ln.get_label() for ln in ax.get_lines()] == ["FCA-MPC: 4 rays no_equilibrium"]
    finally:
        plt.close(fig)
