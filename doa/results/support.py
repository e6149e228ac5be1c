"""True 2-D projections of a domain through its support function (docs/theory.md §9): data in, numbers out.

The projection of a domain ``D`` onto the plane of two outputs, ``Π = {C₂ x : x ∈ D}`` (``C₂`` the two rows
of ``C``), is estimated from two sides:

* **inner**: certified member points.  :mod:`doa.estimator.projection` searches, for each output direction
  ``w``, the state-space ray whose certified boundary point ``r_lo d`` maximises ``wᵀC₂ r_lo d``; every
  point it evaluates whose lower end is ``terminal_set`` is a member of ``D`` (a run from it was certified
  to converge).  :func:`projection_summary` takes the convex hull of their images (and of the sampled rays'
  certified points): ``projection_area``.  Each point is certified; the hull is inside ``Π`` when ``Π`` is
  convex (a convex domain: always inside its hull), and the search's optimality is not certified, so the
  area is an inner estimate, not a bound.
* **outer**: the null-controllable region's bound ``{lo ≤ W x ≤ hi}``
  (:class:`doa.loop.ncr.NullControllableRegion`) contains ``D``; its projection is the convex polygon computed
  exactly here by linear programs (:func:`polytope_projection`): ``projection_area_outer`` (``inf`` when the
  NCR is unbounded in the plane, e.g. a slab: mimo2x5, ADMIRE).

:func:`polytope_projection` is exact up to the LP tolerance: it adds the LP maximiser of every edge normal of
the current polygon until no edge moves (a polytope's projection has finitely many vertices).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

LP_TOL = 1e-9  # relative: an edge whose support exceeds its offset by less than this is final
OUTER_MARGIN = 1e-7  # the outer polygon is scaled by 1 + this about the origin: a bound despite LP rounding
MAX_EDGES = 400  # LPs at most per projection (a polytope's projection has finitely many vertices)
SUMMARY_COLUMNS = ["projection_area", "projection_area_outer", "projection_points", "projection_searches",
                   "projection_sims", "projection_unconverged", "projection_capped"]


def lp_max(A_ub: np.ndarray, b_ub: np.ndarray, c: np.ndarray) -> np.ndarray | None:
    """Return a maximiser of ``cᵀx`` over ``A_ub x ≤ b_ub`` (None when unbounded)."""
    from scipy.optimize import linprog

    res = linprog(-c, A_ub=A_ub, b_ub=b_ub, bounds=[(None, None)] * len(c), method="highs")
    if res.status == 3:  # unbounded
        return None
    if res.status != 0:
        raise ValueError(f"NCR support LP failed: {res.message}")
    return np.asarray(res.x, dtype=float)


def _hull(points: np.ndarray) -> np.ndarray:
    """Counter-clockwise hull vertices of ``points`` (monotone chain; collinear points dropped)."""
    pts = np.unique(np.round(points, 14), axis=0)
    if len(pts) < 3:
        return pts
    pts = pts[np.lexsort((pts[:, 1], pts[:, 0]))]

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    def half(seq):
        out = []
        for p in seq:
            while len(out) >= 2 and cross(out[-2], out[-1], p) <= 0:
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])


def polygon_area(vertices: np.ndarray) -> float:
    """Area of the convex hull of ``vertices`` (0 for fewer than three points or a segment)."""
    v = np.asarray(vertices, dtype=float)
    v = v[np.all(np.isfinite(v), axis=1)] if len(v) else v
    if len(v) < 3:
        return 0.0
    h = _hull(v)
    if len(h) < 3:
        return 0.0
    x, y = h[:, 0], h[:, 1]
    return float(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def polytope_projection(W: np.ndarray, lo: np.ndarray, hi: np.ndarray, C2: np.ndarray) -> np.ndarray | None:
    """Return the vertices (counter-clockwise) of ``{C₂ x : lo ≤ W x ≤ hi}``, or None when it is unbounded.

    None too when the refinement did not converge in :data:`MAX_EDGES` LPs: no bound is claimed.

    Bounded iff both rows of ``C₂`` lie in the row space of ``W`` (otherwise ``C₂`` moves along ``ker W``).
    Starts from the LP maximisers of eight directions and adds, for every edge of the current polygon, the
    maximiser along its outward normal until every edge is supporting (to :data:`LP_TOL`); at most
    :data:`MAX_EDGES` LPs (scipy's HiGHS).  The vertices are scaled by ``1 +`` :data:`OUTER_MARGIN` about the
    origin (inside the set), so the polygon contains the projection despite the LP's rounding.
    """
    W, C2 = np.atleast_2d(np.asarray(W, float)), np.asarray(C2, float)
    if W.shape[0] == 0:
        return None
    sv = np.linalg.svd(W, compute_uv=False)
    rank = int((sv > 1e-12 * sv.max()).sum())
    if np.linalg.matrix_rank(np.vstack([W, C2]), tol=1e-12 * max(sv.max(), 1.0)) > rank:
        return None
    A_ub, b_ub = np.vstack([W, -W]), np.concatenate([hi, -np.asarray(lo, float)])
    pts = []
    for a in np.arange(8) * math.pi / 4:
        x = lp_max(A_ub, b_ub, C2.T @ np.array([math.cos(a), math.sin(a)]))
        if x is None:
            return None
        pts.append(C2 @ x)
    hull = _hull(np.array(pts))
    done: set = set()
    lps = 8
    while lps < MAX_EDGES:
        scale = float(np.abs(hull).max()) or 1.0
        new = None
        for a, b in zip(hull, np.roll(hull, -1, axis=0), strict=True):
            key = (tuple(np.round(a, 10)), tuple(np.round(b, 10)))
            if key in done:
                continue
            e = b - a
            nu = np.array([e[1], -e[0]]) / (np.linalg.norm(e) or 1.0)  # outward for a ccw polygon
            x = lp_max(A_ub, b_ub, C2.T @ nu)
            lps += 1
            if x is None:
                return None
            y = C2 @ x
            if nu @ y > nu @ a + LP_TOL * scale:
                new = y
                break
            done.add(key)
        if new is None:
            return hull * (1 + OUTER_MARGIN)
        hull = _hull(np.vstack([hull, new]))
    return None  # not converged in MAX_EDGES LPs: the hull so far is inside the projection, not a bound


def ncr_rows(ncr) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(W, lo, hi)`` of every supporting interval of an NCR bound (the denser rows of complex pairs too)."""
    W, lo, hi = ncr.W, ncr.lo, ncr.hi
    if ncr.radius_rows is not None:
        Wr, lr, hr = ncr.radius_rows
        W, lo, hi = np.vstack([W, Wr]), np.concatenate([lo, lr]), np.concatenate([hi, hr])
    return np.real(W), np.asarray(lo, float), np.asarray(hi, float)


def member(decided_by: pd.Series, r_lo: pd.Series) -> np.ndarray:
    """Return a mask of the rows whose point ``r_lo d`` is a certified member of the domain.

    Certified member: lower end ``terminal_set`` and r_lo > 0.
    """
    lower = decided_by.astype(str).str.partition("/")[0].to_numpy()
    return (lower == "terminal_set") & (r_lo.to_numpy(float) > 0)


def projection_summary(points: pd.DataFrame, rays: pd.DataFrame | None = None,
                       outputs: tuple[int, int] = (0, 1)) -> pd.DataFrame:
    """Per (fault, controller): the projection's inner and outer areas (:data:`SUMMARY_COLUMNS`).

    ``points``: the table of :func:`doa.estimator.projection.project` (kind ``member``: every point the
    search evaluated; kind ``ncr_vertex``: the NCR projection's vertices, none when it is unbounded).
    ``rays``: the estimate's rows, whose certified points (:func:`member`) join the hull.  Areas are in the
    units of the stored outputs.  ``projection_points`` counts the certified points of the hull's input,
    ``projection_searches`` the ray searches of the support search and ``projection_sims`` their runs;
    ``projection_unconverged`` the output directions whose search ended on its budget, still improving (the
    inner area is then further from the projection; a large count on a plant with an unbounded NCR suggests
    the projection itself is very large or unbounded); ``projection_capped`` the certified points of capped
    searches (converged at ``r_cap``: the domain reaches at least that far along them, the projection may
    be unbounded).
    """
    i, j = outputs
    rows = []
    for (fault, ctl), part in points.groupby(["fault", "controller"], sort=False):
        pts = part[part.kind == "member"]
        ok = member(pts.decided_by, pts.r_lo)
        inner = [pts[["y_a", "y_b"]].to_numpy(float)[ok]]
        if rays is not None and len(rays):
            sub = rays[(rays.fault == fault) & (rays.controller == ctl)]
            keep = member(sub.decided_by, sub.r_lo) & (sub.status != "capped").to_numpy()
            inner.append(sub[[f"y_{i}", f"y_{j}"]].to_numpy(float)[keep])
        inner = np.vstack(inner)
        verts = part[part.kind == "ncr_vertex"][["y_a", "y_b"]].to_numpy(float)
        rows.append({"fault": fault, "controller": ctl, "projection_area": polygon_area(inner),
                     "projection_area_outer": polygon_area(verts) if len(verts) else np.inf,
                     "projection_points": int(len(inner)),
                     "projection_searches": (int((pts.source != "sampled").sum()) if "source" in pts
                                             else len(pts)),
                     "projection_sims": int(pts.n_sims.sum()),
                     "projection_unconverged": int((~pts[pts.best].converged.astype(bool)).sum())
                     if "converged" in pts and "best" in pts else 0,
                     "projection_capped": (int((pts.status == "capped").to_numpy()[ok].sum())
                                           if "status" in pts else 0)})
    return pd.DataFrame(rows, columns=["fault", "controller", *SUMMARY_COLUMNS])


def hull_vertices(points: np.ndarray) -> np.ndarray:
    """Return the closed counter-clockwise hull of ``points`` (first vertex repeated, empty if degenerate)."""
    pts = np.asarray(points, float)
    pts = pts[np.all(np.isfinite(pts), axis=1)] if len(pts) else pts.reshape(0, 2)
    h = _hull(pts) if len(pts) >= 3 else np.zeros((0, 2))
    return np.vstack([h, h[:1]]) if len(h) >= 3 else np.zeros((0, 2))


def projection_path(results) -> Path:
    """Return the path of the support-search table beside a results file: ``<stem>.projection.parquet``."""
    results = Path(results)
    return results.with_name(f"{results.stem}.projection.parquet")


def write_projection(points: pd.DataFrame, results, config_hash: str) -> Path:
    """Write ``points`` beside ``results`` (atomically), tagged with the estimate's configuration hash."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from doa.core.atomic import atomic_path

    table = pa.Table.from_pandas(points, preserve_index=False)
    meta = {"doa.kind": "projection", "doa.config_hash": str(config_hash),
            "doa.projection": json.dumps({k: points.attrs.get(k) for k in ("outputs", "angles", "evals")})}
    table = table.replace_schema_metadata({**(table.schema.metadata or {}), **{k.encode(): v.encode()
                                                                               for k, v in meta.items()}})
    path = projection_path(results)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)
    return path


def read_projection(results, config_hash: str | None) -> pd.DataFrame | None:
    """Return the support-search table of ``results`` if one was written for this configuration, else None.

    A table written for another configuration (the estimate was rerun differently) is not used.
    """
    import pyarrow.parquet as pq

    path = projection_path(results)
    if not path.is_file():
        return None
    table = pq.read_table(path)
    meta = {k.decode(): v.decode() for k, v in (table.schema.metadata or {}).items()}
    if meta.get("doa.kind") != "projection" or meta.get("doa.config_hash") != str(config_hash):
        return None
    points = table.to_pandas()
    points.attrs.update(json.loads(meta.get("doa.projection", "{}")))
    return points
