"""A figure per margin scan: the threshold of each method with its bracket, the paper's point marked.

One band per condition (fixed fault) or per judged segments (scenario); in it one marker per method (circle:
largest holding value, square: smallest), the bracket ``[lo, hi]`` as an error bar (an open end drawn to
the frame with an arrow head), the extra directions of an x0 scale as small dots of the same colour, the
paper's point as a dashed line with its factor-2 band shaded.  The title states the finding: which method
has the widest margin in how many bands, and which verdicts at the paper's point are fragile.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pandas as pd

from doa.core.atomic import save_figure
from doa.figures.domain import COLORS, LABELS, pyplot

SCALAR_LABELS = {"x0_scale": "scale s of the start (x0 → s x0)", "stuck_position": "stuck position",
                 "limit_scale": "scale of the position limits", "event_time": "event time",
                 "ref_period": "reference period", "ref_radius": "reference radius"}
PALETTE = ("tab:blue", "tab:red", "tab:green", "tab:purple", "tab:orange", "tab:brown")
MARKERS = {"largest": "o", "smallest": "s"}


_NAMES: dict[str, str] = {}  # method key -> label of the figure being drawn (scenario methods)


def _label(method: str) -> str:
    return _NAMES.get(method) or LABELS.get(method, method)


def _leader(g: pd.DataFrame, seek: str) -> str | None:
    """Return the method whose bracket lies wholly beyond every other's (None: they overlap, a tie)."""
    g = g.sort_values("threshold", ascending=seek != "largest")
    best, rest = g.iloc[0], g.iloc[1:]
    clear = (best.lo >= rest.hi).all() if seek == "largest" else (best.hi <= rest.lo).all()
    return str(best.method) if clear else None


def finding(part: pd.DataFrame) -> str:
    """One sentence from the rows of a scan: who leads in how many bands, and what is fragile.

    A band is a condition (and seek); with both seeks the holding interval's width is compared.  A method
    leads a band when its bracket is wholly beyond the others' (overlapping brackets are a tie).
    """
    main = part[part.direction.isna() | (part.direction == "x0")]
    decided = main[main.status.isin(["ok", "beyond_range"])]
    lead: dict[str, int] = {}
    bands = ties = 0
    for _, g in decided.groupby("condition", sort=False):
        seeks = set(g.seek)
        if seeks == {"largest", "smallest"}:
            w = g.pivot_table(index="method", columns="seek", values="threshold")
            w = (w["largest"] - w["smallest"]).dropna()
            if len(w) < 2:
                continue
            bands += 1
            top = w.sort_values(ascending=False)
            who = str(top.index[0]) if top.iloc[0] > top.iloc[1] else None
        else:
            if g.method.nunique() < 2:
                continue
            bands += 1
            who = _leader(g, next(iter(seeks)))
        if who is None:
            ties += 1
        else:
            lead[who] = lead.get(who, 0) + 1
    parts = []
    if len(decided) and (decided.status == "beyond_range").all():
        parts.append("every method holds up to the end of the range")
    elif lead:
        who = max(lead, key=lead.get)
        what = "widest holding interval" if set(main.seek) == {"largest", "smallest"} else "widest margin"
        tied = f" ({ties} tied)" if ties else ""
        parts.append(f"{_label(who)} has the {what} in {lead[who]}/{bands}{tied}")
    elif bands:
        parts.append(f"the methods tie in {ties}/{bands} (overlapping brackets)")
    frag = main[main.fragile.fillna(False).astype(bool)]
    if len(frag):
        items = [f"{_label(m)} ({c})" for m, c in zip(frag.method, frag.condition, strict=True)]
        parts.append("fragile within ×2: " + ", ".join(dict.fromkeys(items))[:90])
    elif main.fragile.notna().any():
        parts.append("no verdict flips within ×2 of the paper's point")
    return "; ".join(parts) or "no decided row"


def _colors(methods) -> dict:
    out = {m: COLORS[m] for m in methods if m in COLORS}
    spare = iter([c for c in PALETTE if c not in out.values()])
    for m in methods:
        out.setdefault(m, next(spare, "tab:gray"))
    return out


def _x_axis(part: pd.DataFrame) -> tuple[bool, tuple[float, float]]:
    """Log scale (scales spanning more than 4×) and limits covering every finite value with a margin."""
    vals = np.concatenate([part[c].to_numpy(float) for c in ("threshold", "lo", "hi", "point")])
    vals = vals[np.isfinite(vals)]
    scale_like = part.scalar.iloc[0] in ("x0_scale", "limit_scale")
    if scale_like:
        vals = vals[vals > 0]  # a zero r_lo (nothing seen to converge) is drawn at the frame
    log = bool(scale_like and len(vals) and vals.max() > 4 * vals.min())
    lo_v, hi_v = (vals.min(), vals.max()) if len(vals) else (0.0, 1.0)
    pad = (hi_v / lo_v) ** 0.08 if log else 0.08 * (hi_v - lo_v or 1.0)
    return log, ((lo_v / pad, hi_v * pad) if log else (lo_v - pad, hi_v + pad))


def _draw_method(ax, g: pd.DataFrame, y: float, m: str, color: str, xlim, seen: set) -> None:
    """One method in one band: extra directions, the holding interval, each threshold with its bracket."""
    extra = g[g.direction.notna() & (g.direction != "x0") & np.isfinite(g.threshold)]
    for ok, kind in ((True, "dirs"), (False, "dirs-open")):
        sel = extra[(extra.status == "ok") == ok]
        if len(sel):
            lab = "other directions" if ok else "other directions, search not ok (r_lo shown)"
            ax.scatter(np.clip(sel.threshold, *xlim), np.full(len(sel), y), s=12 if ok else 16, color=color,
                       alpha=0.4 if ok else 0.8, marker="o" if ok else "x",
                       label=lab if kind not in seen else None, zorder=2)
            seen.add(kind)
    rows = g[g.direction.isna() | (g.direction == "x0")]
    decided = rows[np.isfinite(rows.threshold)]
    if set(decided.seek) == {"largest", "smallest"}:  # the holding interval
        ax.plot(sorted(np.clip(decided.threshold, *xlim)), [y, y], color=color, lw=6, alpha=0.25,
                solid_capstyle="butt", label="holding interval" if "band" not in seen else None)
        seen.add("band")
    for r in rows.itertuples(index=False):
        if not np.isfinite(r.threshold):
            ax.text(xlim[0], y, f"  {_label(m)}: {r.status.replace('_', ' ')}", va="center", fontsize=7,
                    color=color)
            continue
        lo, hi = (float(np.clip(v, *xlim)) for v in (r.lo, r.hi))
        ax.plot([lo, hi], [y, y], color=color, lw=2, zorder=3)
        for end, v in ((lo, r.lo), (hi, r.hi)):
            if not np.isfinite(v):
                ax.plot(end, y, marker=">" if v > 0 else "<", color=color, ms=6, zorder=3)
        key = (m, r.seek)
        name = f"{_label(m)} along x0" if r.direction == "x0" else f"{_label(m)}: {r.seek} holding value"
        ax.plot(r.threshold, y, marker=MARKERS.get(r.seek, "o"), color=color, ms=7, zorder=4,
                mec="black" if r.fragile else color, label=None if key in seen else name)
        seen.add(key)


def plot_margin(part: pd.DataFrame, title: str | None = None, labels: dict | None = None):
    """Draw one scan's rows (see the module doc; ``labels``: method key -> legend label)."""
    plt = pyplot()
    _NAMES.clear()
    _NAMES.update(labels or {})
    conds = list(dict.fromkeys(part.condition))
    methods = list(dict.fromkeys(part.method))
    colors = _colors(methods)
    fig, ax = plt.subplots(figsize=(8.5, 1.6 + 0.3 * len(conds) * max(1, len(methods)) ** 0.5))
    log, xlim = _x_axis(part)
    step = 0.7 / max(1, len(methods))
    seen: set = set()
    for ci, cond in enumerate(conds):
        for mi, m in enumerate(methods):
            g = part[(part.condition == cond) & (part.method == m)]
            _draw_method(ax, g, ci - 0.35 + step * (mi + 0.5), m, colors[m], xlim, seen)
    p = float(part.point.iloc[0])
    ax.axvline(p, color="black", ls="--", lw=1, label="the report's point (its run)", zorder=1)
    if p != 0:
        ax.axvspan(*sorted((p / 2, 2 * p)), color="0.9", zorder=0, label="factor-2 band of the point")
    ax.plot([], [], color="0.3", lw=2, label="bracket [lo, hi]; black edge: fragile")
    ax.set_xscale("log" if log else "linear")
    if log:
        from matplotlib.ticker import LogLocator, NullFormatter, ScalarFormatter

        ax.xaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
        ax.xaxis.set_major_formatter(ScalarFormatter())
        ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xlim(*xlim)
    ax.set_yticks(range(len(conds)), conds)
    ax.set_ylim(len(conds) - 0.5, -0.5)
    unit = part.unit.iloc[0]
    ax.set_xlabel(f"{SCALAR_LABELS.get(part.scalar.iloc[0], part.scalar.iloc[0])} [{unit or 'plant units'}]")
    ax.set_ylabel("condition" if part.direction.notna().any() else "segments judged")
    decided = ", ".join(sorted(set(part.decided_by.dropna())))
    text = textwrap.fill(finding(part), 110)
    ax.set_title(f"{title or part.margin.iloc[0]} ({decided})\n{text}", fontsize=9, loc="left")
    ax.grid(axis="x", alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    fig.tight_layout()
    return fig


def write_margin_figures(df: pd.DataFrame, out_dir: str | Path, stem: str, titles: dict | None = None,
                         labels: dict | None = None) -> list[Path]:
    """One PNG per scan (``<stem>-<scan>.png``) in ``out_dir``; ``titles`` and method ``labels`` per scan."""
    from doa.margin.estimate import slug

    plt = pyplot()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, part in df.groupby("margin", sort=False):
        fig = plot_margin(part, (titles or {}).get(name), (labels or {}).get(name))
        path = out_dir / f"{stem}-{slug(str(name))}.png"
        save_figure(fig, path, dpi=130, bbox_inches="tight")
        plt.close(fig)
        paths.append(path)
    return paths
