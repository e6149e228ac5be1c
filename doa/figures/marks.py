"""What a domain figure marks besides certified boundary points (helpers of :mod:`doa.figures.domain`).

* rays whose point is not a certified boundary (``undecided``, ``orbit_heuristic``, ``ok_simulated``,
  ``not_star_shaped``, ``solver_failed``, ``no_certificate``): hollow markers of their own, counted in the
  legend (:data:`UNCERTIFIED`);
* rays added by refinement (:mod:`doa.estimator.refine`): short outward ticks, counted in the legend;
* capped rays: arrows inside the axes towards the frame's edge, their lower bound in the legend (no labels
  on the axes, which collided when several rays were capped);
* an estimate without a domain (``no_equilibrium``): a sentence in the axes;
* the true projection (:mod:`doa.results.support`): the hull of certified member points (inner estimate)
  and the NCR bound's projection (outer bound).

Areas in legends are in the units the axes are drawn in (the caller passes the display factor).
"""

from __future__ import annotations

import numpy as np

# status -> (marker, what the legend says of it)
UNCERTIFIED = {
    "undecided": ("D", "undecided (r_lo only, no boundary found)"),
    "orbit_heuristic": ("v", "orbit heuristic (r_hi by a tolerance test)"),
    "ok_simulated": ("s", "simulated convergence only"),
    "not_star_shaped": ("X", "not star-shaped along the ray"),
    "solver_failed": ("*", "solver failed"),
    "no_certificate": ("P", "no terminal certificate"),
}
NO_DOMAIN = {"no_equilibrium": "no equilibrium at the origin: the domain is empty",
             "no_certificate": "no terminal set certifies this loop: no certified domain"}


def to_edge(p: np.ndarray, ext: np.ndarray) -> np.ndarray:
    """Points beyond the frame moved along their ray onto its edge (inside points unchanged)."""
    scale = np.max(np.abs(p / ext), axis=1, keepdims=True)
    return np.where(scale > 1, p / np.maximum(scale, 1e-300), p)


def uncertified(ax, part, pts: np.ndarray, color: str, label: str) -> None:
    """Hollow markers on the rays whose point is not a certified boundary, one legend entry per status."""
    st = part.status.to_numpy()
    for status, (marker, what) in UNCERTIFIED.items():
        sel = st == status
        if not sel.any():
            continue
        p = pts[sel]
        ax.plot(p[:, 0], p[:, 1], marker, ms=6, mfc="none", mew=1.1, color=color, ls="none",
                label=f"{label}: {int(sel.sum())} of {len(st)} rays {what}")


def refined(ax, part, pts: np.ndarray, ext: np.ndarray, color: str, label: str) -> None:
    """Short outward ticks beside the rays added by refinement (``refine_round > 0``), counted in the legend.

    A tick runs along its ray from 1 % to 4 % of the frame beyond the boundary point (``ext``: the frame's
    half-widths), so the point itself stays drawn as every other ray's.
    """
    if "refine_round" not in part:
        return
    sel = part.refine_round.to_numpy() > 0
    q = pts[sel] / ext
    norm = np.linalg.norm(q, axis=1, keepdims=True)
    keep = np.all(np.isfinite(q), axis=1) & (norm[:, 0] > 0)
    if not keep.any():
        return
    from matplotlib.collections import LineCollection

    q, u = q[keep], q[keep] / norm[keep]
    segs = np.stack([(q + 0.01 * u) * ext, (q + 0.04 * u) * ext], axis=1)
    ax.add_collection(LineCollection(segs, colors=color, linewidths=0.8, alpha=0.8))
    ax.plot([], [], "|", ms=5, mew=0.8, color=color, alpha=0.8, ls="none",
            label=f"{label}: {int(sel.sum())} of {len(sel)} rays added where the boundary was uncertain")


def capped_arrows(ax, pts: np.ndarray, r_lo: np.ndarray, ext: np.ndarray, color: str, label: str,
                  slot: int = 0) -> None:
    """Arrows along each capped ray towards the frame's edge (inside the axes); the bound in the legend.

    ``slot``: the how-many-th controller with capped rays; its arrows sit further in, so that two
    controllers capped on the same ray do not hide each other.
    """
    drawn = 0
    tip = 0.97 - 0.22 * (slot % 3)
    for p in pts:
        if not np.all(np.isfinite(p)) or not np.any(p):
            continue
        edge = p / np.max(np.abs(p / ext))  # the frame's edge along the ray
        ax.annotate("", xy=edge * tip, xytext=edge * (tip - 0.19), annotation_clip=True,
                    arrowprops={"arrowstyle": "-|>", "color": color, "lw": 1.6})
        drawn += 1
    if drawn:
        r = np.asarray(r_lo, float)
        ax.plot([], [], color=color, lw=1.6, marker=">", ms=5,
                label=f"{label}: {drawn} capped rays, no divergence up to r ≥ {np.nanmin(r):.3g}")


def area_text(area: float, lower: bool, bounded: float, factor: float = 1.0) -> str:
    """``area X`` in display units; a lower bound (``≥``) with the area without capped rays when any."""
    if not np.isfinite(area):
        return "area –"
    out = f"area {'≥ ' if lower else ''}{area * factor:.3g}"
    if lower:
        ok = bounded is not None and np.isfinite(bounded) and bounded > 0
        out += f", {bounded * factor:.3g} without capped rays" if ok else ", every ray capped"
    return out


def no_domain(ax, part, color: str, label: str, slot: int) -> bool:
    """Write why a controller has no domain in the axes (every ray ``no_equilibrium``); True when written."""
    st = set(part.status)
    if len(st) != 1 or next(iter(st)) not in NO_DOMAIN:
        return False
    ax.text(0.5, 0.94 - 0.07 * slot, f"{label}: {NO_DOMAIN[next(iter(st))]}", transform=ax.transAxes,
            ha="center", va="top", color=color, fontsize=9,
            bbox={"fc": "white", "ec": color, "alpha": 0.9, "pad": 3})
    ax.plot([], [], color=color, ls="none", marker="o", mfc="none",
            label=f"{label}: {len(part)} rays {next(iter(st))}")
    return True


def projection(ax, inner: np.ndarray, outer: np.ndarray, color: str, label: str, areas: tuple,
               capped: int = 0) -> None:
    """Draw the projection's inner estimate (certified points' hull, solid, filled) and outer bound (dashed).

    ``inner``, ``outer``: closed polygons in display units (empty: not drawn); ``areas``: their areas in
    display units (``inf`` for an unbounded outer bound); ``capped``: certified points at ``r_cap`` among the
    inner ones (then the inner area is a lower bound of a projection that may be unbounded).
    """
    a_in, a_out = areas
    if len(inner):
        ax.fill(inner[:, 0], inner[:, 1], color=color, alpha=0.08, lw=0)
        cap = f", {capped} capped" if capped else ""
        ax.plot(inner[:, 0], inner[:, 1], "-", lw=2, color=color,
                label=f"{label} projection, certified points' hull (inner, area {'≥ ' if capped else ''}"
                      f"{a_in:.3g}{cap})")
    if len(outer):
        ax.plot(outer[:, 0], outer[:, 1], "--", lw=1.2, color=color,
                label=f"{label} NCR projection (outer bound, area {a_out:.3g})")
    elif np.isinf(a_out):
        ax.plot([], [], "--", lw=1.2, color=color, label=f"{label} NCR projection unbounded (outer bound ∞)")
