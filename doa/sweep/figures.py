"""Figures of a sweep: each domain-size metric against the swept parameter (data in, figure out).

One panel per metric of :func:`doa.results.metrics.summarize`, one line per (controller, fault) — and per
value of any other swept parameter — with the 95 % confidence band where the metric has one (bootstrap for
volume ratios of sphere rays, Wilson for the fraction of rays where FCA-MPC wins).  Infeasible points are
gaps.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from doa.controllers import LABELS  # noqa: E402
from doa.core.atomic import save_figure  # noqa: E402
from doa.results.metrics import summarize, sweep_params  # noqa: E402
from doa.results.tables import write_markdown  # noqa: E402

# (column, band columns, title, log scale); a panel is drawn when its column is in the summary
PANELS = [
    ("vol_over_ncr", ("vol_over_ncr_lo", "vol_over_ncr_hi"), "volume / NCR volume (sphere rays)", True),
    ("fca_over_standard", ("fca_over_standard_lo", "fca_over_standard_hi"),
     "volume FCA-MPC / standard MPC", True),
    ("area_common", None, "projected area, rays bounded for every controller", True),
    ("area_over_ncr", None, "projected area / NCR area", False),
    ("area_fca_over_standard", None, "area FCA-MPC / standard MPC", False),
    ("mean_r_over_ncr", None, "mean r_lo / r_ncr per ray", False),
    ("frac_fca_gt_standard", ("frac_lo", "frac_hi"), "fraction of rays FCA-MPC > standard", False),
]


MARKERS = ("o", "s", "^", "D", "v", "P", "X")
STYLES = ("-", "--", "-.", ":")


def _label(key: tuple, names: list[str]) -> str:
    """``FCA-MPC, fault stuck, believed none``: each part of a line's key named."""
    parts = [LABELS.get(key[0], key[0]), f"fault {key[1]}"]
    parts += [f"{name} {value}" for name, value in zip(names, key[2:], strict=False)]
    return ", ".join(parts)


def _plain_log_ticks(ax) -> None:
    """Label a log axis with plain numbers (``60``, not ``6×10¹``); minor ticks at 2 and 5 only."""
    from matplotlib.ticker import FuncFormatter

    def minor(v, _):
        lead = f"{v:.0e}"[0]
        return f"{v:g}" if lead in "25" else ""

    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    ax.yaxis.set_minor_formatter(FuncFormatter(minor))


def _x(values: pd.Series) -> tuple[np.ndarray, list | None]:
    """Numeric positions of the swept values, and tick labels when they are not numbers."""
    num = pd.to_numeric(values, errors="coerce")
    if num.notna().all():
        return num.to_numpy(float), None
    cats = list(dict.fromkeys(values.astype(str)))
    return np.array([cats.index(v) for v in values.astype(str)], dtype=float), cats


def plot_sweep(table: pd.DataFrame, param: str, title: str = ""):
    """Metrics of a summary ``table`` against ``param``; returns the figure."""
    others = [c for c in table.columns if c not in (param, "fault", "controller")
              and c in table.attrs.get("params", [])]
    panels = [p for p in PANELS if p[0] in table.columns and table[p[0]].notna().any()]
    ncol = min(3, max(1, len(panels)))
    nrow = int(np.ceil(len(panels) / ncol)) or 1
    fig, axes = plt.subplots(nrow, ncol, figsize=(5 * ncol, 3.6 * nrow), squeeze=False)
    ok = table[table.get("rays", 0) > 0] if "rays" in table else table
    for ax, (col, band, name, log) in zip(axes.flat, panels, strict=False):  # spare axes: off below
        for i, (key, line) in enumerate(ok.groupby(["controller", "fault", *others], sort=False,
                                                   dropna=False)):
            if line[col].isna().all():
                continue
            line = line.sort_values(param, key=lambda s: pd.to_numeric(s, errors="coerce").fillna(0))
            x, ticks = _x(line[param])
            # identical curves stay visible: each line its own marker and dash, later lines drawn thinner
            (h,) = ax.plot(x, line[col].to_numpy(float), ls=STYLES[i % len(STYLES)],
                           marker=MARKERS[i % len(MARKERS)], ms=6 - min(i, 3), lw=1.8 - 0.3 * min(i, 3),
                           mfc="none", label=_label(key, others))
            if band and band[0] in line:
                ax.fill_between(x, line[band[0]].to_numpy(float), line[band[1]].to_numpy(float),
                                color=h.get_color(), alpha=0.2, lw=0)
            if ticks:
                ax.set_xticks(range(len(ticks)), ticks, rotation=30, fontsize=7)
        if col.endswith("over_standard"):
            ax.axhline(1.0, color="k", lw=0.8, ls=":")
        if log:
            ax.set_yscale("log")
            _plain_log_ticks(ax)
        ax.set_title(name, fontsize=10)
        ax.set_ylabel(col, fontsize=8)
        ax.set_xlabel(param)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(panels):]:
        ax.axis("off")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def sweep_stem(results: str | Path) -> str:
    """Stem of the figures of a sweep's results file: the results file's stem."""
    return Path(results).stem


def write_sweep_figures(df: pd.DataFrame, out_dir: str | Path, stem: str | None = None,
                        table: pd.DataFrame | None = None, svg: bool = False) -> list[Path]:
    """Write one PNG (and SVG with ``svg``) per swept parameter of several values, plus ``<stem>-summary.md``.

    ``stem`` defaults to :func:`sweep_stem` of the results file (``df.attrs['path']``), else to
    ``sweep-<plant>-<parameters>``; ``table`` is the :func:`doa.results.metrics.summarize` table of ``df``
    when the caller has it already.  Every file goes through the atomic writer.
    """
    out_dir = Path(out_dir)
    params = sweep_params(df)
    table = summarize(df, df.attrs.get("infeasible")) if table is None else table.copy()
    table.attrs["params"] = params
    plant = str(df.plant.iloc[0]) if len(df) else "empty"
    if stem is None:
        stem = sweep_stem(df.attrs["path"]) if df.attrs.get("path") else f"sweep-{plant}-{'-'.join(params)}"
    paths = []
    for param in params:
        if table[param].nunique(dropna=True) < 2:
            continue
        fig = plot_sweep(table, param, title=f"{plant}: domain size against {param}")
        for ext in ("png", "svg") if svg else ("png",):
            # tight_layout: fixed
            paths.append(save_figure(fig, out_dir / f"{stem}-vs-{param}.{ext}", dpi=120))
        plt.close(fig)
    paths.append(write_markdown(table, out_dir / f"{stem}-summary.md"))
    return paths
