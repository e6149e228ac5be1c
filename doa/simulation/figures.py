"""The figure of a simulation file (data in, figure out): what ``doa plot`` draws for ``doa simulate``.

Three panels against time: (a) the outputs, (b) the virtual control the controller asked for (``v_d``,
solid) against the one the actuators produced (``B u``, dotted), (c) the actuator positions with their
limits (dashed; a stuck actuator's limits meet at its position).  Names and units come from the file's
metadata (the plant's ``output_names``, ``actuator_names`` and declared units); legends sit outside the
axes, beside the data they label.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from doa.core.atomic import save_figure
from doa.figures.domain import pyplot


def _label(name: str, unit: str | None) -> str:
    return f"{name} [{unit}]" if unit else name


def _family(df: pd.DataFrame, fam: str) -> list[str]:
    """Return the 1-based columns ``fam_1, fam_2, ...`` of ``df``, in order."""
    cols, i = [], 1
    while f"{fam}_{i}" in df.columns:
        cols.append(f"{fam}_{i}")
        i += 1
    return cols


def _common_unit(units: dict, cols: list[str]) -> str | None:
    found = {units.get(c) for c in cols}
    return found.pop() if len(found) == 1 else None


def _draw_limits(ax, df: pd.DataFrame, t, m: int, colors) -> None:
    """Dashed limits of the ``m`` actuators; actuators sharing one limit trajectory share one grey line."""
    groups: dict[bytes, list[int]] = {}
    for i in range(m):
        key = df[[f"lo_{i + 1}", f"hi_{i + 1}"]].to_numpy().tobytes()
        groups.setdefault(key, []).append(i)
    for members in groups.values():
        i = members[0]
        color = colors[i % len(colors)] if len(members) == 1 else "0.35"
        who = ", ".join(str(j + 1) for j in members)
        ax.plot(t, df[f"lo_{i + 1}"], "--", lw=0.8, color=color, label=f"limits of {who}")
        ax.plot(t, df[f"hi_{i + 1}"], "--", lw=0.8, color=color)


def plot_simulation(df: pd.DataFrame, title: str | None = None):
    """Draw a simulation file read by :func:`doa.simulation.files.read_simulation`; returns the figure."""
    plt = pyplot()
    meta = df.attrs
    units = meta.get("units", {})
    outputs, actuators = meta.get("output_names", []), meta.get("actuator_names", [])
    t = df.time_s.to_numpy()
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    fig, axes = plt.subplots(3, 1, figsize=(9, 8.5), sharex=True)

    ys = _family(df, "y")
    for i, col in enumerate(ys):
        name = outputs[i] if i < len(outputs) else f"y{i + 1}"
        axes[0].plot(t, df[col], color=colors[i % len(colors)], label=_label(name, units.get(col)))
        if f"w_{i + 1}" in df.columns:
            axes[0].plot(t, df[f"w_{i + 1}"], "--", lw=0.8, color=colors[i % len(colors)], label=f"w({name})")
    axes[0].set_ylabel(_label("(a) outputs", _common_unit(units, ys)))

    for i, col in enumerate(_family(df, "vd")):
        c = colors[i % len(colors)]
        axes[1].plot(t, df[col], color=c, label=f"desired v{i + 1} (v_d)")
        axes[1].plot(t, df[f"v_{i + 1}"], ":", lw=2, color=c, label=f"produced v{i + 1} (B u)")
    vds = [c for c in df.columns if c.startswith("vd_")]
    axes[1].set_ylabel(_label("(b) virtual control", _common_unit(units, vds)))

    us = _family(df, "u")
    for i, col in enumerate(us):
        name = actuators[i] if i < len(actuators) else f"u{i + 1}"
        stuck = " (stuck)" if len(df) and (df[f"lo_{i + 1}"] == df[f"hi_{i + 1}"]).all() else ""
        axes[2].plot(t, df[col], color=colors[i % len(colors)],
                     label=f"{i + 1}: {_label(name, units.get(col))}{stuck}")
    _draw_limits(axes[2], df, t, len(us), colors)
    axes[2].set_ylabel(_label("(c) actuators, limits dashed", _common_unit(units, us)))
    axes[2].set_xlabel(_label("time", units.get("time_s", "s")))

    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    final = meta.get("final_status", "")
    stop = "" if final in ("", "solved") else f" — stopped at t = {t[-1]:.3g} s ({final})" if len(t) else ""
    axes[0].set_title(title or f"{meta.get('plant', '')} / {meta.get('fault', '')} / "
                               f"{meta.get('controller', '')}: {len(df)} samples{stop}")
    fig.tight_layout()
    return fig


def write_simulation_figures(df: pd.DataFrame, out_dir: str | Path, stem: str,
                             svg: bool = False) -> list[Path]:
    """``<stem>.png`` (and ``<stem>.svg`` with ``svg``) of :func:`plot_simulation` in ``out_dir`` (atomic)."""
    fig = plot_simulation(df)
    try:
        return [save_figure(fig, Path(out_dir) / f"{stem}.{ext}", dpi=130)  # laid out by tight_layout
                for ext in (("png", "svg") if svg else ("png",))]
    finally:
        pyplot().close(fig)
