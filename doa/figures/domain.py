"""Figures of estimates (data in, figure out).

Nothing here simulates or measures: see :mod:`doa.results.metrics`.

``plot_doa`` draws, for one fault, each controller's domain in the plane of two outputs (Figs. 10-12 of the
paper).  Grid rays: the slice boundary through the points ``C r_lo d`` in angle order (refined rays,
``--refine``, at their own angles, marked by short outward ticks) with the NCR bound (dashed; on the
lines ``(C⁺'w)'y = lo, hi``).  Sphere rays: the cloud of their boundary points and the **hull of sampled
boundary points** (dotted: what it is, not the projection); with a support-search table
(:mod:`doa.estimator.projection`) also the **true projection**: the hull of certified member points (solid,
the inner estimate) and the NCR bound's exact projection (dashed, the outer bound).  Conventions (a control
journal's):

* the frame is the domain: it holds every boundary point of a ray that was not capped; NCR bound points
  outside it are drawn on the frame's edge as small open markers ("beyond the frame");
* a point that is not a certified boundary (undecided, orbit heuristic, simulated only, ...) has a hollow
  marker of its own, counted in the legend (:mod:`doa.figures.marks`); an estimate without a domain
  (``no_equilibrium``) says so in the axes;
* a capped ray (no divergence up to ``r_cap``) is an arrow inside the axes towards the frame's edge; the
  legend gives the lower bound ``r ≥ r_lo``;
* areas in the legend are in the units of the axes; the legend sits to the right of the axes in a fixed
  layout (no tight bounding box); axes carry the plant's output names and units (:func:`axis_label`:
  radians are drawn in degrees).
"""

from __future__ import annotations

import math
import textwrap
from collections import ChainMap
from pathlib import Path

import numpy as np
import pandas as pd

from doa.controllers import COLORS as CONTROLLER_COLORS
from doa.controllers import LABELS as CONTROLLER_LABELS
from doa.core.atomic import save_figure
from doa.figures.marks import NO_DOMAIN, area_text, capped_arrows, no_domain, refined, to_edge, uncertified
from doa.figures.marks import projection as draw_projection
from doa.results.metrics import is_grid, plane_outputs, summarize
from doa.results.support import hull_vertices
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
LEGEND = {"loc": "upper left", "bbox_to_anchor": (1.03, 1.0), "fontsize": 7, "frameon": False}
FIGSIZE = (10.5, 5.0)  # a fixed layout: the axes on the left, the legend to their right (no tight bbox)
AXES = (0.11, 0.11, 0.44, 0.79)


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


def _frame(sub: pd.DataFrame, cols: list[str], extra: np.ndarray | None = None) -> np.ndarray:
    """Return the frame's half-widths: the largest bounded boundary point per axis, with a margin.

    ``extra`` points, if any, count as boundary points.
    """
    pts = sub[~sub.status.isin(["capped", *NO_DOMAIN])][cols].to_numpy(float)
    if extra is not None and len(extra):
        pts = np.vstack([pts, extra])
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if not len(pts) or not np.any(pts):
        pts = sub[cols].to_numpy(float)
        pts = pts[np.all(np.isfinite(pts), axis=1)]
    ext = FRAME_MARGIN * np.nanmax(np.abs(pts), axis=0) if len(pts) else np.ones(2)
    return np.where(ext > 0, ext, 1.0)


def _capped(ax, part: pd.DataFrame, pts, capped, ext, color, label) -> None:
    if capped.any():
        slot = getattr(ax, "_doa_capped", 0)  # controllers with capped rays drawn so far on these axes
        capped_arrows(ax, pts[capped], part.r_lo.to_numpy(float)[capped], ext, color, label, slot)
        ax._doa_capped = slot + 1


def _draw_grid(ax, part: pd.DataFrame, cols, ncols, ext, color, label, areas, factor, proj=None) -> None:
    part = part.sort_values("theta")
    pts = part[cols].to_numpy(float)
    capped = (part.status == "capped").to_numpy()
    shown = np.where(capped[:, None], to_edge(pts, ext), pts)
    loop = np.vstack([shown, shown[:1]])
    a = areas.get(part.controller.iloc[0]) if areas else None
    text = (f" ({area_text(a['area'], bool(capped.any()), a['area_uncapped'], factor)})"
            if a is not None else "")
    ok = (part.status == "ok").to_numpy()
    what = "slice boundary" if ok.any() else "slice through r_lo (no certified ray)"
    ax.plot(loop[:, 0], loop[:, 1], "-" if ok.any() else ":", lw=1.2, color=color,
            label=f"{label} {what}{text}")
    ax.plot(pts[ok, 0], pts[ok, 1], "o", ms=2.5, color=color, ls="none")
    uncertified(ax, part, pts, color, label)
    refined(ax, part, shown, ext, color, label)
    ncr = part[ncols].to_numpy(float)
    ax.plot(ncr[:, 0], ncr[:, 1], "--", lw=1, color=color, label=f"{label} NCR bound")
    _capped(ax, part, pts, capped, ext, color, label)


def _draw_cloud(ax, part: pd.DataFrame, cols, ncols, ext, color, label, areas, factor, proj=None) -> None:
    pts = part[cols].to_numpy(float)
    capped = (part.status == "capped").to_numpy()
    a = areas.get(part.controller.iloc[0]) if areas else None
    ok = (part.status == "ok").to_numpy()
    ax.plot(pts[ok, 0], pts[ok, 1], ".", ms=3, color=color, alpha=0.5,
            label=f"{label}: certified boundary points C r_lo d of {int(ok.sum())} sampled rays")
    uncertified(ax, part, pts, color, label)
    hull = hull_vertices(pts[~capped])
    if len(hull):
        text = (f" ({area_text(a['hull_area'], bool(capped.any()), a['hull_area_bounded'], factor)})"
                if a else "")
        ax.plot(hull[:, 0], hull[:, 1], ":", lw=1, color=color,
                label=f"{label}: hull of sampled boundary points{text}")
    if proj is not None:
        draw_projection(ax, proj["inner"], proj["outer"], color, label, proj["areas"], proj["capped"])
    else:
        ncr = part[ncols].to_numpy(float)
        ncr = ncr[np.all(np.isfinite(ncr), axis=1)]
        out = np.max(np.abs(ncr / ext), axis=1) > 1 if len(ncr) else np.zeros(0, bool)
        if len(ncr):
            ax.plot(ncr[~out, 0], ncr[~out, 1], "x", ms=3, color=color, alpha=0.6, ls="none",
                    label=f"{label} NCR bound points")
            if out.any():
                e = to_edge(ncr[out], ext) * 0.995
                ax.plot(e[:, 0], e[:, 1], "o", ms=3.5, mfc="none", color=color, alpha=0.7, ls="none",
                        label=f"{label}: NCR bound point beyond the frame ({int(out.sum())})")
    _capped(ax, part, pts, capped, ext, color, label)


def _projections(projection: pd.DataFrame | None, df: pd.DataFrame, fault: str, cols, fx, fy) -> dict:
    """Per controller: the inner polygon, the outer polygon (display units) and their areas."""
    from doa.results.support import member, projection_summary

    if projection is None or not len(projection):
        return {}
    if list(projection.attrs.get("outputs", plane_outputs(df))) != list(plane_outputs(df)):
        return {}
    summ = projection_summary(projection[projection.fault == fault], df, plane_outputs(df))
    out = {}
    for r in summ.itertuples(index=False):
        p = projection[(projection.fault == fault) & (projection.controller == r.controller)]
        mem = p[p.kind == "member"]
        rays = df[(df.fault == fault) & (df.controller == r.controller)]
        keep = member(rays.decided_by, rays.r_lo) & (rays.status != "capped").to_numpy()
        ok = member(mem.decided_by, mem.r_lo)
        own = mem[["y_a", "y_b"]].to_numpy(float)[ok] * [fx, fy]
        pts = np.vstack([own, rays[cols].to_numpy(float)[keep] * [fx, fy]])
        outer = hull_vertices(p[p.kind == "ncr_vertex"][["y_a", "y_b"]].to_numpy(float) * [fx, fy])
        frame = own[(mem.status != "capped").to_numpy()[ok]]  # the frame holds no capped point (as for rays)
        out[r.controller] = {"inner": hull_vertices(pts), "outer": outer, "capped": r.projection_capped,
                             "frame": frame,
                             "areas": (r.projection_area * fx * fy, r.projection_area_outer * fx * fy)}
    return out


def plot_doa(
    df: pd.DataFrame,
    fault: str,
    ax=None,
    title: str | None = None,
    plant=None,
    areas: dict | None = None,
    legend: bool = True,
    projection: pd.DataFrame | None = None,
):
    """Projected domains of every controller in ``df`` for ``fault``; returns the figure.

    ``plant`` gives the axis names and units (default: loaded by the results' plant name); ``areas`` maps a
    controller to its row of :func:`doa.results.projection.slice_areas` (grid rays) or
    :func:`doa.results.projection.projection_areas` (other rays), written in the legend (in the units of
    the axes); ``projection``: the support-search table (:mod:`doa.estimator.projection`), drawn as the
    projection's inner estimate and the NCR's outer bound.  A new figure has a fixed layout (the legend in
    the right 40 %), so it is saved without a tight bounding box.
    """
    if ax is None:
        fig = pyplot().figure(figsize=FIGSIZE)
        ax = fig.add_axes(AXES)
    else:
        fig = ax.figure
    i, j = plane_outputs(df)
    plant = plant_for(df, plant)
    (xl, fx), (yl, fy) = output_axis(plant, i), output_axis(plant, j)
    sub = df[df.fault == fault].copy()
    cols, ncols = [f"y_{i}", f"y_{j}"], [f"yncr_{i}", f"yncr_{j}"]
    for c, f in zip(cols + ncols, (fx, fy, fx, fy), strict=True):
        sub[c] = sub[c] * f
    proj = _projections(projection, df, fault, [f"y_{i}", f"y_{j}"], fx, fy)
    inner = [p["frame"] for p in proj.values() if len(p["frame"])]
    ext = _frame(sub, cols, np.vstack(inner) if inner else None)
    empty = 0
    for ctl, part in sub.groupby("controller", sort=False):
        color, label = COLORS.get(ctl), LABELS.get(ctl, ctl)
        if no_domain(ax, part, color, label, empty):
            empty += 1
            continue
        draw = _draw_grid if is_grid(part) else _draw_cloud
        draw(ax, part, cols, ncols, ext, color, label, areas, fx * fy, proj.get(ctl))
    ax.set_xlim(-ext[0], ext[0])
    ax.set_ylim(-ext[1], ext[1])
    ax.ticklabel_format(axis="both", style="sci", scilimits=(-3, 4))  # long tick labels would collide
    ax.set_xlabel(xl)
    ax.set_ylabel(yl)
    ax.set_title(
        title or f"{sub.plant.iloc[0] if len(sub) else ''}: domain of attraction, fault '{fault}'",
        fontsize=10 if title is None else 8.5,
    )
    ax.grid(True, alpha=0.3)
    if legend:
        ax.legend(**LEGEND)
    return fig


def figure_stem(results: str | Path) -> str:
    """Stem of the figures of a results file: ``doa-<results file stem>`` (so files never share figures)."""
    return f"doa-{Path(results).stem}"


def figure_formats(svg: bool = False) -> tuple[str, ...]:
    """Return the figure formats: PNG, and SVG only on request (``--svg``, job key ``svg``)."""
    return ("png", "svg") if svg else ("png",)


def write_figures(df: pd.DataFrame, out_dir: str | Path, stem: str | None = None, plant=None,
                  svg: bool = False, projection: pd.DataFrame | None = None) -> list[Path]:
    """One PNG (and an SVG with ``svg``) per fault plus ``<stem>-summary.md`` in ``out_dir``; the paths.

    ``stem`` defaults to :func:`figure_stem` of the results file (``df.attrs['path']``), else to
    ``doa-<plant>``; ``plant`` (names and units of the axes) to the plant loaded once by the results' name;
    ``projection``: the support-search table, drawn and summarised.  Every file goes through the atomic
    writer; the layout is fixed (no tight bounding box).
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
        fig = plot_doa(df, fault, plant=plant, areas=areas, projection=projection)
        for ext in figure_formats(svg):
            paths.append(save_figure(fig, out_dir / f"{stem}-{fault}.{ext}", dpi=130))
        pyplot().close(fig)
    paths.append(write_markdown(summarize(df, projection=projection), out_dir / f"{stem}-summary.md"))
    return paths


def _ratio(tab: pd.DataFrame, col: str, who: str = "fca") -> str:
    """``who``'s area over standard MPC's, formatted (a dash when either is missing)."""
    a = tab.set_index("controller")[col] if col in tab else pd.Series(dtype=float)
    if who in a and "standard" in a and a["standard"] > 0 and np.isfinite(a[who]):
        return f"{a[who] / a['standard']:.3g}"
    return "–"


def plot_figs10_12(projection: pd.DataFrame, slice_: pd.DataFrame, fault: str, plant=None, title: str = "",
                   support: pd.DataFrame | None = None):
    """Figs. 10-12 (left: sphere rays, with the true projection when ``support`` is given) beside the slice.

    Both frames hold every controller of the fault (``fca-lq``: the matched-weight FCA-MPC); each panel's
    title states the area ratio FCA-MPC / standard MPC: on the left the projection's inner areas
    (``projection_area``) when ``support`` (the support-search table) is given, else the hull of the sampled
    boundary points; on the right the slice areas through the rays capped for nobody.  Fixed layout.
    """
    from matplotlib.lines import Line2D

    from doa.results.projection import projection_areas, slice_areas
    from doa.results.support import projection_summary

    plt = pyplot()
    fig = plt.figure(figsize=(15, 5.6))
    axes = [fig.add_axes([0.05, 0.1, 0.28, 0.70]), fig.add_axes([0.39, 0.1, 0.28, 0.70])]
    sub = projection[projection.fault == fault]
    pa = projection_areas(sub)
    sup = support[support.fault == fault] if support is not None else None
    n_states = sum(c.startswith("d_") for c in projection.columns)
    if sup is not None and len(sup):
        ps = projection_summary(sup, sub, plane_outputs(projection))
        what = f"projection (inner) area / standard MPC's: FCA-MPC {_ratio(ps, 'projection_area')}, " \
               f"matched R_v {_ratio(ps, 'projection_area', 'fca-lq')}"
    else:
        what = f"hull of sampled points' area / standard MPC's: FCA-MPC {_ratio(pa, 'hull_area')}, " \
               f"matched R_v {_ratio(pa, 'hull_area', 'fca-lq')}"
    ptitle = f"projection: {sub.ray.nunique()} rays in the {n_states}-D state space, y = C r_lo d\n" + \
        textwrap.fill(what, 62)
    sa = slice_areas(slice_[slice_.fault == fault])
    stitle = (
        f"slice: {slice_[slice_.fault == fault].ray.nunique()} grid rays x = C⁺ y (delay states zero)\n"
        + textwrap.fill(f"area without capped rays / standard MPC's: FCA-MPC {_ratio(sa, 'area_uncapped')}, "
                        f"matched R_v {_ratio(sa, 'area_uncapped', 'fca-lq')}", 62)
    )
    plot_doa(projection, fault, ax=axes[0], title=ptitle, plant=plant, legend=False, projection=sup,
             areas={r.controller: r._asdict() for r in pa.itertuples(index=False)})
    plot_doa(slice_, fault, ax=axes[1], title=stitle, plant=plant, legend=False,
             areas={r.controller: r._asdict() for r in sa.itertuples(index=False)})
    handles, labels = [], []
    for ax, name in ((axes[0], "projection"), (axes[1], "slice")):
        h, lab = ax.get_legend_handles_labels()
        handles += [Line2D([], [], lw=0)] + h
        labels += [f"— {name} —"] + lab
    fig.legend(handles, labels, loc="upper left", bbox_to_anchor=(0.695, 0.83), fontsize=7, frameon=False)
    if title:
        fig.suptitle(title, fontsize=11, x=0.02, ha="left")
    return fig
