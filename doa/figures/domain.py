"""Figures of estimates (data in, figure out; nothing here simulates or measures: see :mod:`doa.results.metrics`).

``plot_doa`` draws, for one fault, the boundary of each controller's domain projected into the plane of
two outputs (Figs. 10-12 of the paper) with that controller's NCR bound points (dashed; for grid rays they
lie on the straight lines ``(C⁺'w)'y = lo, hi``).  Sphere rays show as point clouds with their convex hull
(the outer envelope, :mod:`doa.results.projection`).  Conventions (a control journal's):

* the frame is the domain: it holds every boundary point of a ray that was not capped; NCR bound points
  outside it are drawn on the frame's edge as small open markers ("beyond the frame");
* a capped ray (no divergence up to ``r_cap``) is an arrow leaving the frame along its direction, with its
  lower bound ``r ≥ r_lo`` written beside it;
* the legend sits outside the axes, to the right; axes carry the plant's output names and units
  (:func:`axis_label`: radians are drawn in degrees).
"""

from __future__ import annotations

import math
from collections import ChainMap
from pathlib import Path

import numpy as np
import pandas as pd

from doa.controllers import COLORS as CONTROLLER_COLORS
from doa.controllers import LABELS as CONTROLLER_LABELS
from doa.core.atomic import save_figure
from doa.results.metrics import is_grid, plane_outputs, summarize
from doa.results.tables import write_markdown


def pyplot():
    """Return matplotlib's pyplot on the Agg backend, imported on first use (summaries do not need it)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


# a registered controller's colour and label come from the registry (doa.controllers.register); these are the
# rows of other names: the report's matched-weight FCA-MPC
COLORS = ChainMap({"fca-lq": "tab:purple"}, CONTROLLER_COLORS)
LABELS = ChainMap({"fca-lq": "FCA-MPC, R_v = (B R_u⁻¹ Bᵀ)⁻¹"}, CONTROLLER_LABELS)
DEGREE_UNITS = {"rad": "deg", "rad/s": "deg/s", "rad/s^2": "deg/s²", "rad/s²": "deg/s²"}
FRAME_MARGIN = 1.15  # the frame is this multiple of the largest bounded boundary point, per axis
LEGEND = {"loc": "upper left", "bbox_to_anchor": (1.02, 1.0), "fontsize": 8, "frameon": False}


def display_unit(unit: str | None) -> tuple[str, float]:
    """Return the unit a figure shows and the factor from the stored one: radians become degrees."""
    if not unit:
        return "", 1.0
    if unit in DEGREE_UNITS:
        return DEGREE_UNITS[unit], 180.0 / math.pi
    return unit, 1.0


def axis_label(name: str, unit: str | None) -> str:
    """``name [unit]`` with the displayed unit (no brackets when the plant gives no unit)."""
    shown, _ = display_unit(unit)
    return f"{name} [{shown}]" if shown else name


def plant_for(df: pd.DataFrame, plant=None):
    """Return the plant of a results frame for its names and units (None when it cannot be loaded by name)."""
    if plant is not None or not len(df):
        return plant
    from doa.core.errors import DoaError
    from doa.plant.model import load_plant

    try:
        return load_plant(str(df.plant.iloc[0]))
    except DoaError:
        return None


def output_axis(plant, i: int) -> tuple[str, float]:
    """Axis label and display factor of output ``i`` (``y{i+1}`` without a plant)."""
    if plant is None:
        return f"y{i + 1}", 1.0
    unit = plant.output_units[i] if plant.output_units else ""
    return axis_label(plant.output_names[i], unit), display_unit(unit)[1]


def _frame(sub: pd.DataFrame, cols: list[str]) -> np.ndarray:
    """Half-widths of the frame: the largest bounded boundary point per axis, with a margin."""
    pts = sub[sub.status != "capped"][cols].to_numpy(float)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if not len(pts):
        pts = sub[cols].to_numpy(float)
    ext = FRAME_MARGIN * np.nanmax(np.abs(pts), axis=0) if len(pts) else np.ones(2)
    return np.where(ext > 0, ext, 1.0)


def _to_edge(p: np.ndarray, ext: np.ndarray) -> np.ndarray:
    """Points beyond the frame moved along their ray onto its edge (inside points unchanged)."""
    scale = np.max(np.abs(p / ext), axis=1, keepdims=True)
    return np.where(scale > 1, p / np.maximum(scale, 1e-300), p)


def _capped_arrows(
    ax, pts: np.ndarray, r_lo: np.ndarray, ext: np.ndarray, color: str, label: str, texts: dict
) -> None:
    """Arrows from each capped ray's point (or the frame edge) out of the frame, with ``r ≥ r_lo``."""
    for p, r in zip(pts, r_lo, strict=True):
        if not np.all(np.isfinite(p)) or not np.any(p):
            continue
        edge = _to_edge(p[None], ext)[0]
        edge = edge / np.max(np.abs(edge / ext))  # onto the edge even when the point lies inside
        start = edge * 0.82 if np.max(np.abs(p / ext)) > 0.82 else p
        ax.annotate(
            "",
            xy=edge * 1.12,
            xytext=start,
            annotation_clip=False,
            arrowprops={"arrowstyle": "-|>", "color": color, "lw": 1.6},
        )
        key = (round(float(edge[0] / ext[0]), 2), round(float(edge[1] / ext[1]), 2))
        texts[key] = texts.get(key, 0) + 1  # controllers capped on the same ray: labels stacked inwards
        ax.text(
            *(edge * (0.82 - 0.13 * texts[key])),
            f"r ≥ {r:.2g}",
            color=color,
            fontsize=7,
            ha="center",
            va="center",
            bbox={"fc": "white", "ec": "none", "alpha": 0.7, "pad": 0.5},
        )
    ax.plot([], [], color=color, lw=1.6, marker=">", ms=5, label=label)


def _area_text(area: float, lower: bool, bounded: float) -> str:
    bound = "≥ " if lower else ""
    out = f"area {bound}{area:.3g}"
    if lower:
        out += f", {bounded:.3g} without capped rays"
    return out


def _draw_grid(ax, part: pd.DataFrame, cols, ncols, ext, color, label, areas, texts) -> None:
    part = part.sort_values("theta")
    pts = part[cols].to_numpy(float)
    capped = (part.status == "capped").to_numpy()
    shown = np.where(capped[:, None], _to_edge(pts, ext), pts)
    loop = np.vstack([shown, shown[:1]])
    a = areas.get(part.controller.iloc[0]) if areas else None
    text = f" ({_area_text(a['area'], bool(capped.any()), a['area_uncapped'])})" if a is not None else ""
    ax.plot(loop[:, 0], loop[:, 1], "-o", ms=2.5, color=color, label=f"{label} domain{text}")
    ncr = part[ncols].to_numpy(float)
    ax.plot(ncr[:, 0], ncr[:, 1], "--", lw=1, color=color, label=f"{label} NCR bound")
    _draw_capped(ax, part, pts, capped, ext, color, label, texts)


def _draw_capped(ax, part: pd.DataFrame, pts, capped, ext, color, label, texts) -> None:
    """Capped rays as arrows leaving the frame, each with its lower bound written."""
    if capped.any():
        _capped_arrows(ax, pts[capped], part.r_lo.to_numpy(float)[capped], ext, color,
                       f"{label}: capped ray, no divergence up to r_cap", texts)


def _draw_cloud(ax, part: pd.DataFrame, cols, ncols, ext, color, label, areas, texts) -> None:
    from scipy.spatial import ConvexHull, QhullError

    pts = part[cols].to_numpy(float)
    capped = (part.status == "capped").to_numpy()
    a = areas.get(part.controller.iloc[0]) if areas else None
    inside = pts[~capped]
    ax.plot(
        inside[:, 0],
        inside[:, 1],
        ".",
        ms=3,
        color=color,
        alpha=0.5,
        label=f"{label}: boundary points C r_lo d",
    )
    try:
        hull = ConvexHull(inside)
        cyc = np.append(hull.vertices, hull.vertices[0])
        text = f" ({_area_text(a['hull_area'], bool(capped.any()), a['hull_area_bounded'])})" if a else ""
        ax.plot(inside[cyc, 0], inside[cyc, 1], "-", color=color, label=f"{label} convex hull{text}")
    except (QhullError, ValueError, IndexError):
        pass
    ncr = part[ncols].to_numpy(float)
    ncr = ncr[np.all(np.isfinite(ncr), axis=1)]
    out = np.max(np.abs(ncr / ext), axis=1) > 1 if len(ncr) else np.zeros(0, bool)
    if len(ncr):
        ax.plot(
            ncr[~out, 0], ncr[~out, 1], "x", ms=3, color=color, alpha=0.6, label=f"{label} NCR bound points"
        )
        if out.any():
            e = _to_edge(ncr[out], ext) * 0.995
            ax.plot(
                e[:, 0],
                e[:, 1],
                "o",
                ms=3.5,
                mfc="none",
                color=color,
                alpha=0.7,
                clip_on=False,
                label=f"{label}: NCR bound point beyond the frame ({int(out.sum())})",
            )
    _draw_capped(ax, part, pts, capped, ext, color, label, texts)


def plot_doa(
    df: pd.DataFrame,
    fault: str,
    ax=None,
    title: str | None = None,
    plant=None,
    areas: dict | None = None,
    legend: bool = True,
):
    """Projected domains of every controller in ``df`` for ``fault``; returns the figure.

    ``plant`` gives the axis names and units (default: loaded by the results' plant name); ``areas`` maps a
    controller to its row of :func:`doa.results.projection.slice_areas` (grid rays) or
    :func:`doa.results.projection.projection_areas` (other rays), written in the legend.
    """
    if ax is None:
        fig, ax = pyplot().subplots(figsize=(6.2, 5))
    else:
        fig = ax.figure
    i, j = plane_outputs(df)
    plant = plant_for(df, plant)
    (xl, fx), (yl, fy) = output_axis(plant, i), output_axis(plant, j)
    sub = df[df.fault == fault].copy()
    cols, ncols = [f"y_{i}", f"y_{j}"], [f"yncr_{i}", f"yncr_{j}"]
    for c, f in zip(cols + ncols, (fx, fy, fx, fy), strict=True):
        sub[c] = sub[c] * f
    ext = _frame(sub, cols)
    texts: dict = {}
    for ctl, part in sub.groupby("controller", sort=False):
        draw = _draw_grid if is_grid(part) else _draw_cloud
        draw(ax, part, cols, ncols, ext, COLORS.get(ctl), LABELS.get(ctl, ctl), areas, texts)
    ax.set_xlim(-ext[0], ext[0])
    ax.set_ylim(-ext[1], ext[1])
    ax.set_xlabel(xl)
    ax.set_ylabel(yl)
    ax.set_title(
        title or f"{sub.plant.iloc[0] if len(sub) else ''}: domain of attraction, fault '{fault}'",
        fontsize=10,
    )
    ax.grid(True, alpha=0.3)
    if legend:
        ax.legend(**LEGEND)
    return fig


def figure_stem(results: str | Path) -> str:
    """Stem of the figures of a results file: ``doa-<results file stem>`` (so files never share figures)."""
    return f"doa-{Path(results).stem}"


def write_figures(df: pd.DataFrame, out_dir: str | Path, stem: str | None = None, plant=None) -> list[Path]:
    """One PNG and one SVG per fault plus ``<stem>-summary.md`` in ``out_dir``; returns the paths.

    ``stem`` defaults to :func:`figure_stem` of the results file (``df.attrs['path']``), else to
    ``doa-<plant>``; ``plant`` (names and units of the axes) to the plant loaded once by the results' name.
    Every file goes through the atomic writer.
    """
    from doa.results.projection import projection_areas, slice_areas

    out_dir = Path(out_dir)
    name = str(df.plant.iloc[0]) if len(df) else "empty"
    stem = stem or (figure_stem(df.attrs["path"]) if df.attrs.get("path") else f"doa-{name}")
    plant = plant_for(df, plant)
    paths = []
    for fault in df.fault.unique():
        sub = df[df.fault == fault]
        tab = slice_areas(sub) if is_grid(sub) else projection_areas(sub)
        areas = {r.controller: r._asdict() for r in tab.itertuples(index=False)}
        fig = plot_doa(df, fault, plant=plant, areas=areas)
        for ext in ("png", "svg"):
            paths.append(save_figure(fig, out_dir / f"{stem}-{fault}.{ext}", dpi=130, bbox_inches="tight"))
        pyplot().close(fig)
    paths.append(write_markdown(summarize(df), out_dir / f"{stem}-summary.md"))
    return paths


def _ratio(tab: pd.DataFrame, col: str, who: str = "fca") -> str:
    """``who``'s area over standard MPC's, formatted (a dash when either is missing)."""
    a = tab.set_index("controller")[col]
    if who in a and "standard" in a and a["standard"] > 0:
        return f"{a[who] / a['standard']:.3g}"
    return "–"


def plot_figs10_12(projection: pd.DataFrame, slice_: pd.DataFrame, fault: str, plant=None, title: str = ""):
    """Figs. 10-12 as the paper made them (left, sphere rays projected) beside the C⁺ slice (right).

    Both frames hold every controller of the fault (``fca-lq``: the matched-weight FCA-MPC); each panel's
    title states the area ratio FCA-MPC / standard MPC (hull areas on the left, slice areas through the
    rays capped for nobody on the right).  Returns the figure.
    """
    from doa.results.projection import projection_areas, slice_areas

    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.2))
    pa = projection_areas(projection[projection.fault == fault])
    sa = slice_areas(slice_[slice_.fault == fault])
    n_rays = projection[projection.fault == fault].ray.nunique()
    n_states = sum(c.startswith("d_") for c in projection.columns)
    ptitle = (
        f"projection: {n_rays} rays in the {n_states}-D state space, y = C r_lo d\n"
        f"hull area / standard MPC's: FCA-MPC {_ratio(pa, 'hull_area')}, "
        f"matched R_v {_ratio(pa, 'hull_area', 'fca-lq')}"
    )
    stitle = (
        f"slice: {slice_[slice_.fault == fault].ray.nunique()} grid rays x = C⁺ y (delay states zero)\n"
        f"area without capped rays / standard MPC's: FCA-MPC {_ratio(sa, 'area_uncapped')}, "
        f"matched R_v {_ratio(sa, 'area_uncapped', 'fca-lq')}"
    )
    plot_doa(
        projection,
        fault,
        ax=axes[0],
        title=ptitle,
        plant=plant,
        legend=False,
        areas={r.controller: r._asdict() for r in pa.itertuples(index=False)},
    )
    plot_doa(
        slice_,
        fault,
        ax=axes[1],
        title=stitle,
        plant=plant,
        legend=False,
        areas={r.controller: r._asdict() for r in sa.itertuples(index=False)},
    )
    from matplotlib.lines import Line2D

    handles, labels = [], []
    for ax, name in ((axes[0], "projection"), (axes[1], "slice")):
        h, lab = ax.get_legend_handles_labels()
        handles += [Line2D([], [], lw=0)] + h
        labels += [f"— {name} —"] + lab
    fig.legend(handles, labels, loc="upper left", bbox_to_anchor=(1.0, 0.95), fontsize=8, frameon=False)
    if title:
        fig.suptitle(title, fontsize=11, x=0.02, ha="left")
    fig.tight_layout()
    return fig
