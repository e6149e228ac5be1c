"""Figs. 10-12 as the paper made them: boundary points of state-space rays projected into the output plane.

The paper bisects along rays of the *state space* and projects the boundary points ``r_lo d`` into the
plane of two outputs, ``y = C r_lo d``.  Its figures show an outer curve through those points; here the
outer envelope is the **convex hull** of the projected points (the natural choice for a cloud of points:
it is the smallest convex set containing them, and it needs no ordering of the rays, which sphere rays
lack).  The hull is an *inner* estimate of the true projection of the domain: every hull point is a convex
combination of projected boundary points, and the projection of a convex domain is convex; the domain of a
constrained MPC need not be convex, so the hull is a summary, not a bound.  The grid rays of
``jobs/figs10-12.toml`` are a different object, a *slice*: rays ``x = C⁺ y`` (every delay state zero), one per
angle of the plane.

Data in, numbers out (nothing here simulates or draws):

* :func:`hull_area` — area of the convex hull of projected points;
* :func:`projection_areas` — per (fault, controller): hull area with and without capped rays (a capped ray
  holds the lower bound ``r_lo``; dropping it hides the direction where a controller never diverged);
* :func:`slice_areas` — the same for grid rays (shoelace, every ray versus the rays capped for nobody);
* :func:`homogeneity` — the check that ``tighter`` is ``none`` scaled by 1/2 (radii ratio 1/2, areas 1/4);
* :func:`lq_equivalent_Rv` — the FCA-MPC weight ``R_v = (B R_u⁻¹ Bᵀ)⁻¹`` that makes its stage cost equal
  to standard MPC's for the least-``R_u``-norm actuator vector producing ``v``.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from doa.results.metrics import shoelace

PROJECTION_COLUMNS = [
    "fault",
    "controller",
    "rays",
    "capped",
    "hull_area",
    "hull_area_bounded",
    "hull_area_lower_bound",
]


def hull_area(points: np.ndarray) -> float:
    """Area of the convex hull of ``points`` (shape (q, 2)); 0 for fewer than 3 or collinear points."""
    from scipy.spatial import ConvexHull, QhullError

    pts = np.asarray(points, dtype=float)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if len(pts) < 3:
        return 0.0
    try:
        return float(ConvexHull(pts).volume)  # in 2-D, "volume" is the area
    except QhullError:  # collinear
        return 0.0


def _plane(df: pd.DataFrame) -> list[str]:
    from doa.results.metrics import plane_outputs

    i, j = plane_outputs(df)
    return [f"y_{i}", f"y_{j}"]


def projection_areas(df: pd.DataFrame) -> pd.DataFrame:
    """Hull areas of the projected boundary points ``C r_lo d`` per (fault, controller).

    ``hull_area`` takes every ray (a capped ray at its lower bound ``r_lo``: then the area is a lower bound,
    ``hull_area_lower_bound``), ``hull_area_bounded`` only the rays that were not capped.  Rays whose search
    ended ``not_star_shaped``, ``undecided`` or ``solver_failed`` count with their ``r_lo`` (the largest
    radius seen to converge), like the estimate's own projection.
    """
    cols = _plane(df)
    rows = []
    for (fault, ctl), part in df.groupby(["fault", "controller"], sort=False):
        capped = (part.status == "capped").to_numpy()
        pts = part[cols].to_numpy(float)
        rows.append(
            {
                "fault": fault,
                "controller": ctl,
                "rays": len(part),
                "capped": int(capped.sum()),
                "hull_area": hull_area(pts),
                "hull_area_bounded": hull_area(pts[~capped]),
                "hull_area_lower_bound": bool(capped.any()),
            }
        )
    return pd.DataFrame(rows, columns=PROJECTION_COLUMNS)


def slice_areas(df: pd.DataFrame) -> pd.DataFrame:
    """Shoelace areas of grid-ray slices per (fault, controller): every ray, and without any capped ray.

    ``area`` goes through every ray's ``r_lo`` (a lower bound when a ray is capped), ``area_uncapped`` through
    the rays capped for no controller of the fault (the common directions; the area the FCA/standard ratio of
    :func:`doa.results.metrics.summarize` uses), ``capped`` counts this controller's capped rays.
    """
    cols = _plane(df)
    rows = []
    for fault, sub in df.groupby("fault", sort=False):
        capped_any = sub.groupby("ray").status.apply(lambda s: bool((s == "capped").any()))
        keep = set(capped_any[~capped_any].index)
        for ctl, part in sub.groupby("controller", sort=False):
            part = part.sort_values("theta")
            common = part[part.ray.isin(keep)]
            rows.append(
                {
                    "fault": fault,
                    "controller": ctl,
                    "rays": len(part),
                    "capped": int((part.status == "capped").sum()),
                    "area": shoelace(part[cols].to_numpy(float)),
                    "area_uncapped": shoelace(common[cols].to_numpy(float)) if len(common) >= 3 else np.nan,
                    "rays_uncapped": len(common),
                }
            )
    return pd.DataFrame(rows)


def homogeneity(
    df: pd.DataFrame, scaled: str = "tighter", base: str = "none", factor: float = 0.5
) -> pd.DataFrame:
    """Check that fault ``scaled`` is fault ``base`` with every limit times ``factor``, from the radii.

    When every actuator limit is multiplied by ``s`` (and the origin stays inside), the MPC problems are
    positively homogeneous: ``x`` feasible with plan ``V`` under the limits ``L`` iff ``s x`` with ``s V``
    under ``s L``; the terminal set and the NCR scale the same way, so every radius scales by ``s`` and every
    area by ``s²``.  Per controller: the paired ratios ``r_lo(scaled) / r_lo(base)`` on the rays ``ok`` under
    both (median and the largest deviation from ``factor``, relative), and the area ratio of the grid
    slice or of the projected hull, both without capped rays (expected ``factor²``).
    """
    grid = bool(np.isfinite(df.theta).all())
    # grid: the slice through the rays capped for nobody (a capped ray's r_lo is r_cap, which does not scale)
    area = (
        slice_areas(df).drop(columns="area").rename(columns={"area_uncapped": "area"})
        if grid
        else projection_areas(df).rename(columns={"hull_area_bounded": "area"})
    )
    rows = []
    for ctl, sub in df[df.fault.isin([scaled, base])].groupby("controller", sort=False):
        w = sub.pivot_table(index="ray", columns="fault", values="r_lo")
        st = sub.pivot_table(index="ray", columns="fault", values="status", aggfunc="first")
        if scaled not in w or base not in w:
            continue
        ok = (st[scaled] == "ok") & (st[base] == "ok")
        q = (w[scaled] / w[base])[ok].to_numpy(float)
        a = area[area.controller == ctl].set_index("fault").area
        rows.append(
            {
                "controller": ctl,
                "rays": int(ok.sum()),
                "factor": factor,
                "median_ratio": float(np.median(q)) if q.size else np.nan,
                "max_rel_dev": float(np.max(np.abs(q / factor - 1))) if q.size else np.nan,
                "area_ratio": float(a[scaled] / a[base]) if {scaled, base} <= set(a.index) else np.nan,
                "area_expected": factor**2,
            }
        )
    return pd.DataFrame(rows)


def lq_equivalent_Rv(B: np.ndarray, R_u: np.ndarray) -> np.ndarray:
    """``(B R_u⁻¹ Bᵀ)⁻¹``: the virtual-control weight equal to min ``u'R_u u`` over ``B u = v``.

    For any ``v``, ``min {u' R_u u : B u = v} = v' (B R_u⁻¹ Bᵀ)⁻¹ v`` (the minimiser is the ``R_u``-weighted
    pseudo-inverse).  With it, FCA-MPC's stage cost equals standard MPC's on the actuator vector its allocator
    would choose under the weight ``R_u``: the LQ-equivalent comparison of the two controllers.
    """
    B = np.asarray(B, dtype=float)
    M = B @ np.linalg.solve(np.asarray(R_u, dtype=float), B.T)
    Rv = np.linalg.inv(M)
    return (Rv + Rv.T) / 2
