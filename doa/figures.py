"""Figures and summaries of estimates (data in, figure out; nothing here simulates).

``plot_doa`` draws, for one fault, the boundary of each controller's domain projected into the plane of
two outputs (Figs. 10-12 of the paper) with that controller's NCR bound points (dashed; for grid rays they
lie on the straight lines ``(C⁺'w)'y = lo, hi``).  Sphere rays show as point clouds with convex hulls.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from .tables import markdown_table


def pyplot():
    """matplotlib's pyplot on the Agg backend, imported on first use (summaries do not need it)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt

COLORS = {"fca": "tab:blue", "standard": "tab:red", "unconstrained": "tab:green"}
LABELS = {"fca": "FCA-MPC", "standard": "standard MPC"}


def shoelace(points: np.ndarray) -> float:
    """Area of the polygon through ``points`` (shape (q, 2)) in the given order (absolute value)."""
    x, y = points[:, 0], points[:, 1]
    return float(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def _outputs(df: pd.DataFrame) -> tuple[int, int]:
    cfg = df.attrs.get("config") or {}
    out = cfg.get("outputs", [0, 1])
    return int(out[0]), int(out[1])


def _is_grid(part: pd.DataFrame) -> bool:
    return bool(np.isfinite(part.theta).all())


def plot_doa(df: pd.DataFrame, fault: str, ax=None, title: str | None = None):
    """Projected domains of every controller in ``df`` for ``fault``; returns the figure."""
    from scipy.spatial import ConvexHull, QhullError

    if ax is None:
        fig, ax = pyplot().subplots(figsize=(6, 5))
    else:
        fig = ax.figure
    i, j = _outputs(df)
    sub = df[df.fault == fault]
    # capped rays (no bound found up to r_cap) are drawn at the edge of the view, marked with triangles
    bounded = sub[sub.status != "capped"]
    finite = np.vstack([bounded[[f"y_{i}", f"y_{j}"]].to_numpy(), bounded[[f"yncr_{i}", f"yncr_{j}"]].to_numpy()])
    extent = 1.15 * np.nanmax(np.abs(finite), axis=0) if len(bounded) else np.ones(2)  # per axis
    for ctl, part in sub.groupby("controller", sort=False):
        color = COLORS.get(ctl, None)
        label = LABELS.get(ctl, ctl)
        pts = part[[f"y_{i}", f"y_{j}"]].to_numpy()
        ncr = part[[f"yncr_{i}", f"yncr_{j}"]].to_numpy()
        capped = (part.status == "capped").to_numpy()
        scale = np.abs(pts / extent).max(axis=1, keepdims=True)  # > 1: outside the view
        pts = np.where(capped[:, None] & (scale > 1), pts / np.maximum(scale, 1e-300), pts)
        if _is_grid(part):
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


def summary(df: pd.DataFrame) -> pd.DataFrame:
    """Per (fault, controller): rays, statuses, projected areas (grid rays), FCA/standard ratio, r_lo/r_ncr.

    ``area`` is the shoelace area through every ray's boundary point; a capped ray contributes its last
    converged radius, so with capped rays it is a lower bound (``area_lower_bound``).  ``area_common`` uses
    only the rays bounded for every controller of that fault, so the controllers are compared on the same
    directions; the FCA/standard ratio is taken on it.  ``fca_wins`` is the fraction of rays where FCA-MPC's
    ``r_lo`` exceeds standard MPC's.
    """
    i, j = _outputs(df)
    recs = []
    for fault, fpart in df.groupby("fault", sort=False):
        bad = set(fpart.ray[fpart.status == "capped"])
        # rays whose search ended not_star_shaped/undecided/solver_failed give no radius to compare
        wide = fpart[fpart.status.isin(("ok", "capped"))].pivot_table(index="ray", columns="controller",
                                                                       values="r_lo").dropna()
        wins = float((wide["fca"] > wide["standard"]).mean()) if {"fca", "standard"} <= set(wide) else np.nan
        for ctl, part in fpart.groupby("controller", sort=False):
            area = area_common = np.nan
            if _is_grid(part) and len(part) >= 3:
                order = np.argsort(part.theta.to_numpy())
                pts = part[[f"y_{i}", f"y_{j}"]].to_numpy()[order]
                area = shoelace(pts)
                keep = ~np.isin(part.ray.to_numpy()[order], list(bad))
                area_common = shoelace(pts[keep]) if keep.sum() >= 3 else np.nan
            finite = np.isfinite(part.r_ncr)
            ratio = (part.r_lo[finite] / part.r_ncr[finite]).to_numpy()
            recs.append({"fault": fault, "controller": ctl, "rays": len(part),
                         "ok": int((part.status == "ok").sum()),
                         "other_status": ",".join(f"{s}:{c}" for s, c in part.status.value_counts().items()
                                                  if s != "ok"),
                         "area": area, "area_lower_bound": bool((part.status == "capped").any()),
                         "area_common": area_common,
                         "mean_r_lo_over_r_ncr": float(ratio.mean()) if ratio.size else np.nan,
                         "min_r_lo_over_r_ncr": float(ratio.min()) if ratio.size else np.nan,
                         "fca_wins": wins, "n_sims": int(part.n_sims.sum()), "n_steps": int(part.n_steps.sum())})
    out = pd.DataFrame(recs)
    if len(out):
        std = out[out.controller == "standard"].set_index("fault").area_common
        out["area_ratio_fca_over_standard"] = [
            a / std.get(f, np.nan) if c == "fca" else np.nan
            for f, c, a in zip(out.fault, out.controller, out.area_common)
        ]
    return out


def write_figures(df: pd.DataFrame, out_dir: str | Path, stem: str | None = None) -> list[Path]:
    """One PNG and one SVG per fault plus ``<stem>-summary.md`` in ``out_dir``; returns the paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    plant = str(df.plant.iloc[0]) if len(df) else "empty"
    stem = stem or f"doa-{plant}"
    paths = []
    for fault in df.fault.unique():
        fig = plot_doa(df, fault)
        for ext in ("png", "svg"):
            p = out_dir / f"{stem}-{fault}.{ext}"
            fig.savefig(p, dpi=130, bbox_inches="tight")
            paths.append(p)
        pyplot().close(fig)
    table = summary(df)
    p = out_dir / f"{stem}-summary.md"
    p.write_text(markdown_table(table))
    paths.append(p)
    return paths
