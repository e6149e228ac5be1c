"""Figures of estimates (data in, figure out; nothing here simulates or measures: see :mod:`doa.metrics`).

``plot_doa`` draws, for one fault, the boundary of each controller's domain projected into the plane of
two outputs (Figs. 10-12 of the paper) with that controller's NCR bound points (dashed; for grid rays they
lie on the straight lines ``(C⁺'w)'y = lo, hi``).  Sphere rays show as point clouds with convex hulls.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from .atomic import save_figure
from .metrics import is_grid, plane_outputs, summarize
from .tables import write_markdown


def pyplot():
    """Return matplotlib's pyplot on the Agg backend, imported on first use (summaries do not need it)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt

COLORS = {"fca": "tab:blue", "standard": "tab:red", "unconstrained": "tab:green"}
LABELS = {"fca": "FCA-MPC", "standard": "standard MPC"}


def plot_doa(df: pd.DataFrame, fault: str, ax=None, title: str | None = None):
    """Projected domains of every controller in ``df`` for ``fault``; returns the figure."""
    from scipy.spatial import ConvexHull, QhullError

    if ax is None:
        fig, ax = pyplot().subplots(figsize=(6, 5))
    else:
        fig = ax.figure
    i, j = plane_outputs(df)
    sub = df[df.fault == fault]
    # capped rays (no bound found up to r_cap) are drawn at the edge of the view, marked with triangles
    bounded = sub[sub.status != "capped"]
    finite = np.vstack([bounded[[f"y_{i}", f"y_{j}"]].to_numpy(),
                        bounded[[f"yncr_{i}", f"yncr_{j}"]].to_numpy()])
    extent = 1.15 * np.nanmax(np.abs(finite), axis=0) if len(bounded) else np.ones(2)  # per axis
    for ctl, part in sub.groupby("controller", sort=False):
        color = COLORS.get(ctl, None)
        label = LABELS.get(ctl, ctl)
        pts = part[[f"y_{i}", f"y_{j}"]].to_numpy()
        ncr = part[[f"yncr_{i}", f"yncr_{j}"]].to_numpy()
        capped = (part.status == "capped").to_numpy()
        scale = np.abs(pts / extent).max(axis=1, keepdims=True)  # > 1: outside the view
        pts = np.where(capped[:, None] & (scale > 1), pts / np.maximum(scale, 1e-300), pts)
        if is_grid(part):
            order = np.argsort(part.theta.to_numpy())
            loop = np.vstack([pts[order], pts[order][:1]])
            ax.plot(loop[:, 0], loop[:, 1], "-o", ms=2.5, color=color, label=f"{label} domain")
            ax.plot(ncr[order, 0], ncr[order, 1], "--", lw=1, color=color, label=f"{label} NCR bound")
            if capped.any():
                ax.plot(pts[capped, 0], pts[capped, 1], "^", ms=7, color=color,
                        label=f"{label}: no bound up to r_cap (capped)")
        else:
            ax.plot(pts[:, 0], pts[:, 1], ".", ms=3, color=color, alpha=0.5, label=f"{label} boundary points")
            try:
                hull = ConvexHull(pts)
                cyc = np.append(hull.vertices, hull.vertices[0])
                ax.plot(pts[cyc, 0], pts[cyc, 1], "-", color=color, label=f"{label} hull")
            except QhullError:
                pass
    ax.set_xlim(-extent[0], extent[0])
    ax.set_ylim(-extent[1], extent[1])
    ax.set_xlabel(f"output y{i + 1}")
    ax.set_ylabel(f"output y{j + 1}")
    ax.set_title(title or f"{sub.plant.iloc[0] if len(sub) else ''}: domain of attraction, fault '{fault}'")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def figure_stem(results: str | Path) -> str:
    """Stem of the figures of a results file: ``doa-<results file stem>`` (so files never share figures)."""
    return f"doa-{Path(results).stem}"


def write_figures(df: pd.DataFrame, out_dir: str | Path, stem: str | None = None) -> list[Path]:
    """One PNG and one SVG per fault plus ``<stem>-summary.md`` in ``out_dir``; returns the paths.

    ``stem`` defaults to :func:`figure_stem` of the results file (``df.attrs['path']``), else to
    ``doa-<plant>``.  Every file goes through the atomic writer.
    """
    out_dir = Path(out_dir)
    plant = str(df.plant.iloc[0]) if len(df) else "empty"
    stem = stem or (figure_stem(df.attrs["path"]) if df.attrs.get("path") else f"doa-{plant}")
    paths = []
    for fault in df.fault.unique():
        fig = plot_doa(df, fault)
        for ext in ("png", "svg"):
            paths.append(save_figure(fig, out_dir / f"{stem}-{fault}.{ext}", dpi=130, bbox_inches="tight"))
        pyplot().close(fig)
    paths.append(write_markdown(summarize(df), out_dir / f"{stem}-summary.md"))
    return paths
