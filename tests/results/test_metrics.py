"""Domain-size metrics against truth: known volumes, regular polygons, Wilson intervals, capped rays."""

import math

import numpy as np
import pandas as pd
import pytest

from doa.estimator.rays import sphere_rays
from doa.results.metrics import (
    fraction_greater,
    log_unit_ball,
    radial_volume,
    shoelace,
    summarize,
    volume_ratio,
    wilson,
)


def unit_ball(n):
    return math.exp(log_unit_ball(n))


@pytest.mark.parametrize("n, exact", [(1, 2.0), (2, math.pi), (3, 4 * math.pi / 3),
                                      (14, math.pi ** 7 / 5040)])
def test_unit_ball_volume(n, exact):
    assert unit_ball(n) == pytest.approx(exact, rel=1e-13)


def test_ball_in_14_dimensions_is_exact():
    D = sphere_rays(14, 64, 0).D
    est = radial_volume(np.full(len(D), 2.0), 14)
    assert est.value == pytest.approx(unit_ball(14) * 2.0 ** 14, rel=1e-12)
    assert est.lo == pytest.approx(est.value, rel=1e-12) and est.hi == pytest.approx(est.value, rel=1e-12)
    # radii of 1e30 would overflow r^14 in linear arithmetic; log space keeps the ratio exact
    ratio = volume_ratio(np.full(64, 1e30), np.full(64, 2e30), 14)
    assert ratio.value == pytest.approx(2.0 ** -14, rel=1e-12)


def ellipsoid_radius(D, a):
    return 1.0 / np.sqrt(((D / a) ** 2).sum(axis=1))


def slab_ball_radius(D, h, R):
    with np.errstate(divide="ignore"):
        return np.minimum(R, h / np.abs(D[:, 0]))


def slab_ball_volume(n, h, R):
    """{|x_1| <= h} ∩ {|x| <= R}: the disc minus two segments (n = 2), the ball minus two caps (n = 3)."""
    if n == 2:
        return math.pi * R ** 2 - 2 * (R ** 2 * math.acos(h / R) - h * math.sqrt(R ** 2 - h ** 2))
    c = R - h
    return 4 / 3 * math.pi * R ** 3 - 2 * math.pi * c ** 2 * (3 * R - c) / 3


CASES = {
    "ellipsoid-14d": (14, lambda D: ellipsoid_radius(D, np.linspace(0.8, 1.25, 14)),
                      unit_ball(14) * np.prod(np.linspace(0.8, 1.25, 14))),
    "ellipsoid-3d": (3, lambda D: ellipsoid_radius(D, np.array([0.5, 1.0, 3.0])), 4 * math.pi / 3 * 1.5),
    "slab-ball-2d": (2, lambda D: slab_ball_radius(D, 0.5, 1.0), slab_ball_volume(2, 0.5, 1.0)),
    "slab-ball-3d": (3, lambda D: slab_ball_radius(D, 0.5, 1.0), slab_ball_volume(3, 0.5, 1.0)),
}


@pytest.mark.parametrize("case", CASES)
def test_volume_converges_within_its_confidence_interval(case):
    n, radius, truth = CASES[case]
    widths = []
    for K in (256, 1024, 4096):
        est = radial_volume(radius(sphere_rays(n, K, seed=1).D), n, seed=2)
        assert est.lo <= truth <= est.hi, (K, est, truth)
        widths.append((est.hi - est.lo) / truth)
    assert widths[0] > widths[1] > widths[2]  # the interval narrows as rays are added (about 1/sqrt(K))
    assert widths[2] < 0.4 * widths[0]  # 16 times the rays: 1/4 of the width, up to sampling noise


def test_volume_ratio_of_ellipsoid_to_ball_is_within_its_interval():
    a = np.linspace(0.8, 1.25, 14)
    D = sphere_rays(14, 2048, seed=3).D
    ratio = volume_ratio(ellipsoid_radius(D, a), np.full(len(D), 1.1), 14)
    truth = np.prod(a / 1.1)
    assert ratio.lo <= truth <= ratio.hi and ratio.n == 2048 and ratio.n_inf == 0


def test_infinite_radii_make_an_infinite_volume_and_are_left_out_of_ratios():
    r = np.array([1.0, np.inf, 2.0, 3.0])
    est = radial_volume(r, 3)
    assert est.value == np.inf and est.n_inf == 1
    ratio = volume_ratio(r, np.array([2.0, 2.0, np.inf, 6.0]), 3)
    assert ratio.n == 2 and ratio.n_inf == 2
    assert ratio.value == pytest.approx((1 + 27) / (8 + 216))


@pytest.mark.parametrize("q", [3, 4, 5, 6, 7, 12, 64])
@pytest.mark.parametrize("clockwise", [False, True])
def test_shoelace_area_of_a_regular_polygon(q, clockwise):
    R, start = 2.5, 0.3
    t = start + 2 * np.pi * np.arange(q) / q
    pts = R * np.column_stack([np.cos(t), np.sin(t)]) + np.array([10.0, -4.0])  # area is shift invariant
    if clockwise:
        pts = pts[::-1]
    assert shoelace(pts) == pytest.approx(0.5 * q * R ** 2 * math.sin(2 * math.pi / q), rel=1e-12)


@pytest.mark.parametrize("k, n, lo, hi", [(0, 8, 0.0, 0.32440756), (8, 8, 0.67559244, 1.0),
                                          (5, 10, 0.23659309, 0.76340691)])
def test_wilson_interval(k, n, lo, hi):
    assert wilson(k, n) == pytest.approx((lo, hi), abs=1e-7)


def test_fraction_greater_uses_the_relative_margin():
    est = fraction_greater([1.0, 2.0, 3.0, 1.0005], [1.0, 1.0, 4.0, 1.0], rel=1e-3)
    assert est.value == 0.25 and est.n == 4 and est.lo < 0.25 < est.hi


def _grid_frame(radii: dict, K: int = 16, capped=()):
    """Rows of a grid estimate with boundary points on circles of the given radii (one per controller)."""
    rows = []
    for ctl, r in radii.items():
        for i in range(K):
            th = 2 * np.pi * i / K
            rows.append({"plant": "p", "fault": "f", "controller": ctl, "ray": i, "theta": th,
                         "r_lo": r, "r_hi": r * 1.001, "r_ncr": 4.0,
                         "status": "capped" if (ctl, i) in capped else "ok",
                         "d_0": np.cos(th), "d_1": np.sin(th), "y_0": r * np.cos(th), "y_1": r * np.sin(th),
                         "yncr_0": 4 * np.cos(th), "yncr_1": 4 * np.sin(th)})
    df = pd.DataFrame(rows)
    df.attrs["config"] = {"rays": f"grid:{K}", "tol": 1e-3, "outputs": [0, 1]}
    return df


def test_summary_of_grid_rays_areas_ratios_and_fractions():
    K = 16
    table = summarize(_grid_frame({"fca": 1.0, "standard": 2.0}, K)).set_index("controller")
    polygon = 0.5 * K * math.sin(2 * math.pi / K)
    assert table.loc["fca", "area"] == pytest.approx(polygon)
    assert table.loc["standard", "area"] == pytest.approx(4 * polygon)
    assert table.loc["fca", "area_over_ncr"] == pytest.approx(1 / 16)
    assert table.loc["fca", "area_fca_over_standard"] == pytest.approx(0.25)
    assert table.loc["fca", "mean_r_over_ncr"] == pytest.approx(0.25)
    assert table.loc["fca", "frac_fca_gt_standard"] == 0.0


def test_brief_is_the_keys_and_the_brief_columns_of_the_one_summary():
    from doa.results.metrics import BRIEF_COLUMNS, METRIC_COLUMNS, brief

    table = summarize(_grid_frame({"fca": 1.0, "standard": 2.0}))
    short = brief(table)
    assert list(short.columns[:2]) == ["fault", "controller"]
    assert set(short.columns[2:]) == set(BRIEF_COLUMNS) & set(table.columns)
    assert "frac_lo" in table and "frac_lo" not in short and "area" in short
    pd.testing.assert_frame_equal(short, table[short.columns])  # the same numbers under the same names
    assert set(table.columns) - {"fault", "controller"} <= set(METRIC_COLUMNS)


def test_capped_rays_give_lower_bounds_and_ratios_on_the_common_rays():
    K = 16
    df = _grid_frame({"fca": 3.0, "standard": 2.0}, K, capped={("standard", 5)})
    table = summarize(df).set_index("controller")
    assert table.loc["standard", "capped"] == 1 and table.loc["standard", "area_lower_bound"]
    assert not table.loc["fca", "area_lower_bound"]
    polygon = 0.5 * K * math.sin(2 * math.pi / K)
    assert table.loc["fca", "area"] == pytest.approx(9 * polygon)
    # ray 5 cut
    common = 9 * (polygon - 0.5 * math.sin(2 * math.pi / K) * 2 + 0.5 * math.sin(4 * math.pi / K))
    assert table.loc["fca", "area_common"] == pytest.approx(common)
    assert table.loc["fca", "area_fca_over_standard"] == pytest.approx(9 / 4)
    assert table.loc["fca", "frac_fca_gt_standard"] == 1.0  # by r_lo, per ray


def test_rays_without_a_radial_value_are_left_out():
    """not_star_shaped / undecided rays give no radius: NaN, dropped from the volume (a ball stays a ball)."""
    import pandas as pd

    from doa.results.metrics import radial_volume, radius

    part = pd.DataFrame({"status": ["ok", "capped", "not_star_shaped", "undecided", "ok"],
                         "r_lo": [1.0, 5.0, 9.0, 9.0, 1.0]})
    r = radius(part)
    assert r[0] == 1.0 and np.isinf(r[1]) and np.isnan(r[2]) and np.isnan(r[3])
    est = radial_volume(np.array([1.0, 1.0, np.nan]), 3)
    assert est.value == pytest.approx(4 / 3 * np.pi) and est.n == 2
