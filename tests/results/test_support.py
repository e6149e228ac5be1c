"""True 2-D projections, the numbers: the NCR polygon by LPs against vertex enumeration, areas, membership."""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd
import pytest
from scipy.spatial import ConvexHull

from doa.results.support import (
    member,
    polygon_area,
    polytope_projection,
    projection_summary,
    read_projection,
    write_projection,
)


def _enumerated(W, lo, hi, C2):
    """Independent truth: each vertex of the parallelotope {lo <= W x <= hi} (W square), projected, hulled."""
    Winv = np.linalg.inv(W)
    corners = np.array(list(itertools.product(*zip(lo, hi, strict=True))))
    y = (C2 @ Winv @ corners.T).T
    return ConvexHull(y).volume, y


@pytest.mark.parametrize("seed", range(4))
def test_ncr_polygon_is_the_exact_projection_of_a_parallelotope(seed):
    rng = np.random.default_rng(seed)
    n = 5
    W = rng.normal(size=(n, n))
    lo, hi = -rng.uniform(0.5, 2, n), rng.uniform(0.5, 2, n)
    C2 = rng.normal(size=(2, n))
    truth, y = _enumerated(W, lo, hi, C2)
    verts = polytope_projection(W, lo, hi, C2)
    area = polygon_area(verts)
    assert truth <= area <= truth * (1 + 1e-6)  # outer (by its margin) and exact to it
    hull = ConvexHull(y)
    for v in verts:  # every vertex found lies on the true polygon (scaled by the margin)
        assert np.all(hull.equations[:, :2] @ (v / (1 + 1e-7)) + hull.equations[:, 2]
                      <= 1e-7 * np.abs(y).max())


def test_ncr_polygon_is_unbounded_along_a_slab():
    # one anti-stable mode in 3-D: the NCR is a slab, its projection onto (x1, x2) the whole plane
    W, lo, hi = np.array([[1.0, 0.5, 0.0]]), np.array([-1.0]), np.array([2.0])
    assert polytope_projection(W, lo, hi, np.eye(3)[:2]) is None
    # ... unless both outputs are functions of the modal coordinate alone: then a segment (area 0)
    C2 = np.array([[1.0, 0.5, 0.0], [2.0, 1.0, 0.0]])
    assert polygon_area(polytope_projection(W, lo, hi, C2)) == pytest.approx(0.0, abs=1e-12)
    assert polytope_projection(np.zeros((0, 3)), np.zeros(0), np.zeros(0), np.eye(3)[:2]) is None


def test_polygon_area_of_known_sets():
    sq = np.array([[0, 0], [2, 0], [2, 2], [0, 2], [1, 1], [0.5, 1.5]], float)
    assert polygon_area(sq) == pytest.approx(4.0)
    assert polygon_area(np.array([[0, 0], [1, 1], [2, 2]], float)) == 0.0
    assert polygon_area(np.zeros((2, 2))) == 0.0


def _points(rows):
    return pd.DataFrame(rows, columns=["fault", "controller", "kind", "y_a", "y_b", "r_lo", "decided_by",
                                       "n_sims"])


def test_only_certified_points_make_the_inner_area():
    m = [("none", "fca", "member", x, y, 1.0, "terminal_set/ncr_bound", 3)
         for x, y in ((1, 1), (-1, 1), (-1, -1), (1, -1))]
    far = [("none", "fca", "member", 10.0, 10.0, 1.0, "simulated/ncr_bound", 3),  # not certified
           ("none", "fca", "member", -10.0, 10.0, 0.0, "none/ncr_exit", 3)]  # r_lo = 0
    ncr = [("none", "fca", "ncr_vertex", x, y, np.nan, "", 0)
           for x, y in ((3, 3), (-3, 3), (-3, -3), (3, -3))]
    s = projection_summary(_points(m + far + ncr)).iloc[0]
    assert s.projection_area == pytest.approx(4.0) and s.projection_area_outer == pytest.approx(36.0)
    assert s.projection_points == 4 and s.projection_searches == 6 and s.projection_sims == 18
    assert s.projection_unconverged == 0  # no "best"/"converged" columns: nothing to count
    s = projection_summary(_points(m)).iloc[0]
    assert s.projection_area_outer == np.inf  # no NCR vertex: the NCR's projection is unbounded
    lower = member(pd.Series(["terminal_set/cap", "simulated/ncr_bound", "terminal_set/band_test"]),
                   pd.Series([2.0, 2.0, 0.0]))
    assert lower.tolist() == [True, False, False]


def test_the_table_beside_a_results_file_is_used_only_for_its_configuration(tmp_path):
    pts = _points([("none", "fca", "member", 1.0, 1.0, 1.0, "terminal_set/ncr_bound", 3)])
    pts.attrs.update(outputs=[0, 1], angles=8, evals=24)
    res = tmp_path / "est.parquet"
    path = write_projection(pts, res, "abc")
    assert path.name == "est.projection.parquet"
    back = read_projection(res, "abc")
    assert back.attrs["angles"] == 8 and back.y_a.tolist() == [1.0]
    assert read_projection(res, "other") is None and read_projection(tmp_path / "x.parquet", "abc") is None


def test_capped_certified_points_are_counted():
    pts = _points([("none", "fca", "member", x, y, 1.0,
                    "terminal_set/cap" if x > 5 else "terminal_set/ncr_bound", 3)
                   for x, y in ((1, 1), (-1, 1), (-1, -1), (1e6, -1))])
    pts["status"] = np.where(pts.y_a > 5, "capped", "ok")
    s = projection_summary(pts).iloc[0]
    assert s.projection_capped == 1 and s.projection_area > 1e5  # the capped point is a member: it counts
    pts.loc[pts.status == "capped", "decided_by"] = "simulated/cap"  # not certified: neither area nor count
    s = projection_summary(pts).iloc[0]
    assert s.projection_capped == 0 and s.projection_area == pytest.approx(2.0)
