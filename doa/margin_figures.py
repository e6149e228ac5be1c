"""A figure per margin scan: the threshold of each method with its bracket, the paper's point marked.

One band per condition (fixed fault) or per judged segments (scenario); in it one marker per method (circle:
largest holding value, square: smallest), the bracket ``[lo, hi]`` as an error bar (an open end drawn to
the frame with an arrow head), the extra directions of an x0 scale as small dots of the same colour, the
paper's point as a dashed line with its factor-2 band shaded.  The title states the finding: which method
has the widest margin in how many bands, and which verdicts at the paper's point are fragile.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from .figures import COLORS, LABELS, pyplot

SCALAR_LABELS = {"x0_scale": "scale of x0 (|x| / |x0| along the ray)", "stuck_position": "stuck position",
                 "limit_scale": "scale of the position limits", "event_time": "event time",
                 "ref_period": "reference period", "ref_radius": "reference radius"}
PALETTE = ("tab:blue", "tab:red", "tab:green", "tab:purple", "tab:orange", "tab:brown")
MARKERS = {"largest": "o", "smallest": "s"}


def _label(method: str) -> str:
    return LABELS.get(method, method)


def _leader(g: pd.DataFrame, seek: str) -> str | None:
    """The method whose bracket lies wholly beyond every other's (None: brackets overlap, a tie)."""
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
    if lead:
        who = max(lead, key=lead.get)
        what = "widest holding interval" if set(main.seek) == {"largest", "smallest"} else "widest margin"
        parts.append(f"{_label(who)} has the {what} in {lead[who]}/{bands}" + (f" ({ties} tied)" if ties else ""))
    elif bands:
        parts.append(f"the methods tie in {ties}/{bands}")
    frag = main[main.fragile.fillna(False).astype(bool)]
    if len(frag):
        items = [f"{_label(m)} ({c})" for m, c in zip(frag.method, frag.condition, strict=True)]
        parts.append("fragile within ×2: " + ", ".join(dict.fromkeys(items))[:90])
    elif main.fragile.notna().any():
        parts.append("no verdict flips within ×2 of the paper's point")
    return "; ".join(parts) or "no decided row"


def _colors(methods) -> dict:
    out, spare = {}, iter(PALETTE)
    for m in methods:
        out[m] = COLORS.get(m) or next(spare, "tab:gray")
    return out


def plot_margin(part: pd.DataFrame, title: str | None = None):
    """The figure of one scan's rows (see the module doc); returns the figure."""
    plt = pyplot()
    conds = list(dict.fromkeys(part.condition))
    methods = list(dict.fromkeys(part.method))
    colors = _colors(methods)
    fig, ax = plt.subplots(figsize=(8.5, 1.6 + 0.3 * len(conds) * max(1, len(methods)) ** 0.5))
    vals = np.concatenate([part[c].to_numpy(float) for c in ("threshold", "lo", "hi")] + [part.point.to_numpy(float)])
    vals = vals[np.isfinite(vals)]
    if part.scalar.iloc[0] in ("x0_scale", "limit_scale"):
        vals = vals[vals > 0]  # a zero r_lo (nothing seen to converge) is drawn at the frame
    log = bool(part.scalar.iloc[0] in ("x0_scale", "limit_scale") and len(vals) and (vals > 0).all()
               and vals.max() > 4 * vals.min())
    lo_v, hi_v = (vals.min(), vals.max()) if len(vals) else (0.0, 1.0)
    pad = (hi_v / lo_v) ** 0.08 if log else 0.08 * (hi_v - lo_v or 1.0)
    xlim = (lo_v / pad, hi_v * pad) if log else (lo_v - pad, hi_v + pad)
    step = 0.7 / max(1, len(methods))
    seen = set()
    for ci, cond in enumerate(conds):
        for mi, m in enumerate(methods):
            y = ci - 0.35 + step * (mi + 0.5)
            g = part[(part.condition == cond) & (part.method == m)]
            extra = g[g.direction.notna() & (g.direction != "x0") & np.isfinite(g.threshold)]
            for ok, kind in ((True, "dirs"), (False, "dirs-open")):
                sel = extra[(extra.status == "ok") == ok]
                if len(sel):
                    lab = "other directions" if ok else "other directions, search not ok (r_lo shown)"
                    ax.scatter(np.clip(sel.threshold, *xlim), np.full(len(sel), y), s=12 if ok else 16,
                               color=colors[m], alpha=0.4 if ok else 0.8, marker="o" if ok else "x",
                               label=lab if kind not in seen else None, zorder=2)
                    seen.add(kind)
            main = g[(g.direction.isna() | (g.direction == "x0")) & np.isfinite(g.threshold)]
            if set(main.seek) == {"largest", "smallest"}:  # the holding interval
                ax.plot(sorted(np.clip(main.threshold, *xlim)), [y, y], color=colors[m], lw=6, alpha=0.25,
                        solid_capstyle="butt", label="holding interval" if "band" not in seen else None)
                seen.add("band")
            for r in g[g.direction.isna() | (g.direction == "x0")].itertuples(index=False):
                if not np.isfinite(r.threshold):
                    ax.text(xlim[0], y, f"  {_label(m)}: {r.status.replace('_', ' ')}", va="center", fontsize=7,
                            color=colors[m])
                    continue
                lo, hi = (float(np.clip(v, *xlim)) for v in (r.lo, r.hi))
                ax.plot([lo, hi], [y, y], color=colors[m], lw=2, zorder=3)
                for end, v in ((lo, r.lo), (hi, r.hi)):
                    if not np.isfinite(v):
                        ax.plot(end, y, marker=">" if v > 0 else "<", color=colors[m], ms=6, zorder=3)
                key = (m, r.seek)
                ax.plot(r.threshold, y, marker=MARKERS.get(r.seek, "o"), color=colors[m], ms=7, zorder=4,
                        mec="black" if r.fragile else colors[m],
                        label=(f"{_label(m)} along x0" if r.direction == "x0" else f"{_label(m)}: {r.seek} holding value")
                        if key not in seen else None)
                seen.add(key)
    p = float(part.point.iloc[0])
    ax.axvline(p, color="black", ls="--", lw=1, label="paper's point", zorder=1)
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
    ax.set_ylabel("condition" if part.decided_by.str.contains("certified").any() else "segments judged")
    decided = ", ".join(sorted(set(part.decided_by.dropna())))
    ax.set_title(f"{title or part.margin.iloc[0]} ({decided})\n{finding(part)}", fontsize=9, loc="left")
    ax.grid(axis="x", alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    fig.tight_layout()
    return fig


def write_margin_figures(df: pd.DataFrame, out_dir: str | Path, stem: str, titles: dict | None = None) -> list[Path]:
    """One PNG per scan (``<stem>-<scan>.png``) in ``out_dir``; returns the paths."""
    from .margin_estimate import slug

    plt = pyplot()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, part in df.groupby("margin", sort=False):
        fig = plot_margin(part, (titles or {}).get(name))
        path = out_dir / f"{stem}-{slug(str(name))}.png"
        fig.savefig(path, dpi=130, bbox_inches="tight")
        plt.close(fig)
        paths.append(path)
    return paths
