"""Figures of the scenario jobs, drawn from stored records (data in, figure out).

Figs. 2-4, 6-8 (one method each): (a) outputs with the reference, (b) desired v_d against produced v = Bu,
(c) ‖v_d − Bu‖∞ on a log axis (the paper's discrepancy claims), (d) actuator positions with their limits —
a stuck actuator drawn thick from its stick on, its pinned limits with it.  Conventions: units from the plant
file on every axis (radians drawn in degrees), the scenario's events labelled on the time axis, legends
outside the data, a title that states the verdict of the run (:func:`verdict`).  Also: the methods overlaid,
one panel per output (:func:`plot_overlay`), the planar robot's path in its workspace frame with a run that
leaves it marked as failed (:func:`plot_workspace`), and Fig. 9's dynamic feasible regions.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from doa.core.atomic import save_figure  # noqa: E402
from doa.figures.domain import axis_label, display_unit  # noqa: E402
from doa.simulation.scenarios import Segment, segment_rows  # noqa: E402

# ``sc`` below is a :class:`doa.simulation.scenarios.Scenario`; it is not imported, so that
# doa.simulation.scenarios may import this module without an import cycle.
LEGEND = {"loc": "upper left", "bbox_to_anchor": (1.01, 1.0), "fontsize": 7, "frameon": False}
FLOOR = 1e-17  # ‖v_d − Bu‖ below this is drawn at it (a log axis has no zero)


def _unit(units: tuple, i: int) -> str:
    return units[i] if units else ""


def _one_unit(units: tuple) -> tuple[str, float]:
    """Return the shared display unit of a group of signals (the first one's), and its factor."""
    return display_unit(units[0] if units else "")


def verdict(df: pd.DataFrame, sc, key: str) -> str:
    """Return the run's verdict for a title: segment classes, first unstable segment, stop or frame exit."""
    rec = df[df.method == key]
    exit_t = workspace_exit(rec, sc)
    if exit_t is not None:
        return f"failed: leaves the workspace at {exit_t:.1f} s"
    final = str(rec.final_status.iloc[0])
    if final != "solved":
        return f"stopped at {rec.time_s.iloc[-1]:.1f} s ({final.replace('_', ' ')})"
    segs = sc.segments or (Segment("whole run", 0.0, sc.duration_s),)
    sub = pd.DataFrame([r for g in segs for r in segment_rows(rec, _only(sc, key), g)])
    bad = [(g, s) for g, s in zip(segs, sub.stability, strict=True) if s != "stable"]
    if not bad:
        return "stable in every segment" if len(segs) > 1 else "stable"
    g, s = bad[0]
    return f"{s} after {g.from_s:g} s ({g.name})" if len(segs) > 1 else s


def _only(sc, key: str):
    import dataclasses

    return dataclasses.replace(sc, methods=tuple(m for m in sc.methods if m.key == key))


def workspace_exit(rec: pd.DataFrame, sc) -> float | None:
    """Time (s) the end effector first leaves the frame spanned by the motors (None: it never does)."""
    plant = sc.plant
    if plant.motors is None or not plant.position_states:
        return None
    lo, hi = plant.motors.min(axis=0), plant.motors.max(axis=0)
    xy = rec[[f"x_{i}" for i in plant.position_states]].to_numpy(float)
    out = np.flatnonzero(np.any((xy < lo) | (xy > hi), axis=1))
    return float(rec.time_s.iloc[out[0]]) if out.size else None


def _events(axes, sc) -> None:
    """Vertical lines at the events, labelled on the top axis."""
    Ts = sc.plant.Ts
    names = {}
    for ev in sc.events:
        t = ev.t * Ts
        text = {"fault": f"{ev.fault}", "reset": "reset", "stick": f"stick u{(ev.actuator or 0) + 1}"}.get(
            ev.kind, ev.kind
        )
        names[t] = f"{names[t]} + {text}" if t in names else text
    for ax in axes:
        for t in names:
            ax.axvline(t, color="0.55", lw=0.7, ls=":")
    for n, (t, text) in enumerate(sorted(names.items())):  # alternate heights: close events stay legible
        axes[0].annotate(
            text,
            xy=(t, 1.0),
            xycoords=("data", "axes fraction"),
            xytext=(2, 2 + 9 * (n % 2)),
            textcoords="offset points",
            fontsize=7,
            color="0.3",
            rotation=0,
            va="bottom",
        )


def _stuck(sc) -> dict[int, int]:
    """Actuator (0-based) -> sample of its stick, from the events (``stick``) and the start faults."""
    return {int(ev.actuator): int(ev.t) for ev in sc.events if ev.kind == "stick" and ev.actuator is not None}


def plot_method(df: pd.DataFrame, sc, key: str, title: str | None = None):
    """Plot outputs, v_d vs Bu, ‖v_d − Bu‖∞ (log) and actuator positions with limits for one method."""
    plant = sc.plant
    rec = df[df.method == key]
    t = rec.time_s.to_numpy()
    fig, axes = plt.subplots(
        4, 1, figsize=(10, 10.5), sharex=True, gridspec_kw={"height_ratios": [3, 3, 1.6, 3]}
    )
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    yu, fy = _one_unit(plant.output_units)
    for i in range(plant.k):
        axes[0].plot(t, fy * rec[f"y_{i}"], color=colors[i], label=plant.output_names[i])
        if sc.reference.get("kind", "zero") != "zero":
            axes[0].plot(
                t,
                fy * rec[f"w_{i}"],
                "--",
                color=colors[i],
                lw=0.8,
                label=f"reference {plant.output_names[i]}",
            )
    axes[0].set_ylabel(axis_label("(a) outputs", yu))
    vu, fv = _one_unit(plant.virtual_units)
    for i in range(plant.d):
        axes[1].plot(t, fv * rec[f"vd_{i}"], color=colors[i], label=f"desired v{i + 1}")
        axes[1].plot(
            t, fv * rec[f"v_{i}"], ":", color=colors[i], lw=2, label=f"produced v{i + 1} = (Bu){i + 1}"
        )
    axes[1].set_ylabel(axis_label("(b) virtual control", vu))
    gap = (
        np.abs(
            rec[[f"vd_{i}" for i in range(plant.d)]].to_numpy()
            - rec[[f"v_{i}" for i in range(plant.d)]].to_numpy()
        ).max(axis=1)
        * fv
    )
    axes[2].semilogy(t, np.maximum(gap, FLOOR), color="k", lw=1, label=f"‖v_d − Bu‖∞ (max {gap.max():.2g})")
    axes[2].set_ylim(FLOOR / 3, max(1.0, 3 * gap.max()))
    axes[2].set_ylabel(axis_label("(c) ‖v_d − Bu‖∞", vu))
    _actuators(axes[3], rec, sc, colors)
    axes[3].set_xlabel("time [s]")
    _events(axes, sc)
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(**LEGEND)
    axes[0].set_title(title or f"{sc.name}: {key} — {verdict(df, sc, key)}", fontsize=10, loc="left", pad=24)
    fig.tight_layout()
    return fig


def _actuators(ax, rec: pd.DataFrame, sc, colors) -> None:
    plant = sc.plant
    t = rec.time_s.to_numpy()
    uu, fu = _one_unit(plant.actuator_units)
    stuck = _stuck(sc)
    for i in range(plant.m):
        c = colors[i % len(colors)]
        ax.plot(t, fu * rec[f"u_{i}"], color=c, lw=1, label=plant.actuator_names[i])
        ax.plot(t, fu * rec[f"lo_{i}"], "--", color=c, lw=0.6)
        ax.plot(t, fu * rec[f"hi_{i}"], "--", color=c, lw=0.6)
        if i in stuck:
            after = rec.t.to_numpy() >= stuck[i]
            if after.any():
                pos = fu * float(rec[f"u_{i}"].to_numpy()[after][0])
                ax.plot(
                    t[after],
                    fu * rec[f"u_{i}"].to_numpy()[after],
                    color=c,
                    lw=4,
                    alpha=0.45,
                    label=f"{plant.actuator_names[i]} stuck at {pos:.3g} {uu}".rstrip(),
                )
    ax.plot([], [], "--", color="0.4", lw=0.6, label="limits (pinned when stuck)")
    ax.set_ylabel(axis_label("(d) actuators", uu))


def plot_overlay(df: pd.DataFrame, sc, keys=None, title: str = ""):
    """Every method overlaid, one panel per output (the transients the paper compares)."""
    plant = sc.plant
    keys = keys or [m.key for m in sc.methods]
    labels = {m.key: m.label for m in sc.methods}
    yu, fy = _one_unit(plant.output_units)
    fig, axes = plt.subplots(plant.k, 1, figsize=(10, 2.4 * plant.k + 1), sharex=True, squeeze=False)
    axes = axes[:, 0]
    for j, key in enumerate(keys):
        rec = df[df.method == key]
        for i, ax in enumerate(axes):
            ax.plot(
                rec.time_s,
                fy * rec[f"y_{i}"],
                lw=1,
                color=f"C{j}",
                label=f"{labels.get(key, key)}: {verdict(df, sc, key)}" if i == 0 else None,
            )
            if j == 0 and sc.reference.get("kind", "zero") != "zero":
                ax.plot(rec.time_s, fy * rec[f"w_{i}"], "k--", lw=0.8, label="reference" if i == 0 else None)
    for i, ax in enumerate(axes):
        ax.set_ylabel(axis_label(plant.output_names[i], _unit(plant.output_units, i)))
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    _events(list(axes), sc)
    axes[0].legend(**LEGEND)
    axes[0].set_title(title or f"{sc.name}: methods overlaid", fontsize=10, loc="left", pad=24)
    fig.tight_layout()
    return fig


def plot_workspace(df: pd.DataFrame, sc, title: str = ""):
    """Plot the end effector's path in the motors' frame; a run leaving it is marked as failed."""
    plant = sc.plant
    lo, hi = plant.motors.min(axis=0), plant.motors.max(axis=0)
    i, j = plant.position_states[:2]
    fig, ax = plt.subplots(figsize=(7.5, 6))
    ax.add_patch(plt.Rectangle(lo, *(hi - lo), fill=False, lw=1.5, color="k", label="workspace frame"))
    ax.plot(plant.motors[:, 0], plant.motors[:, 1], "ks", ms=6, label="motors")
    first = df[df.method == sc.methods[0].key]
    if sc.reference.get("kind", "zero") != "zero":
        ax.plot(first.w_0, first.w_1, "k--", lw=0.8, label="reference")
    for n, mt in enumerate(sc.methods):
        rec = df[df.method == mt.key]
        xy = rec[[f"x_{i}", f"x_{j}"]].to_numpy(float)
        ext = workspace_exit(rec, sc)
        ax.plot(xy[:, 0], xy[:, 1], lw=1, color=f"C{n}", label=f"{mt.label}: {verdict(df, sc, mt.key)}")
        if ext is not None:
            k = int(np.argmin(np.abs(rec.time_s.to_numpy() - ext)))
            ax.plot(*xy[k], "x", color=f"C{n}", ms=11, mew=2.5)
    ax.plot([], [], "x", color="0.3", ms=9, mew=2, label="failed: leaves the frame")
    pad = 0.15 * (hi - lo)
    ax.set_xlim(lo[0] - pad[0], hi[0] + pad[0])
    ax.set_ylim(lo[1] - pad[1], hi[1] + pad[1])
    ax.set_aspect("equal")
    ax.set_xlabel(axis_label(plant.output_names[0], _unit(plant.output_units, 0)))
    ax.set_ylabel(axis_label(plant.output_names[1], _unit(plant.output_units, 1)))
    ax.grid(True, alpha=0.3)
    ax.legend(**LEGEND)
    ax.set_title(title or f"{sc.name}: end-effector path in the workspace", fontsize=10, loc="left")
    fig.tight_layout()
    return fig


def region_polygons(df: pd.DataFrame, sc, key: str, samples) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """Dynamic feasible regions (eq. 25) of the ``dynamic-fca`` run ``key`` at the given samples.

    Rebuilt from the record (state, previous position, current bounds) with the controller's own
    :func:`doa.controllers.comparators.dynamic_allocator`.  Returns ``(t, vertices (q, 2), v_d (2,))``.
    """
    from doa.controllers.comparators import dynamic_allocator, rate_weight

    mt = next(m for m in sc.methods if m.key == key)
    fault = sc.plant.fault(mt.fault)
    W_p = rate_weight(sc.plant, fault, mt.params.get("W_p"))
    rec = df[df.method == key].set_index("t")
    out = []
    for t in samples:
        if t not in rec.index or t - 1 not in rec.index:
            continue
        row, prev = rec.loc[t], rec.loc[t - 1]
        x = row[[f"x_{i}" for i in range(sc.plant.n)]].to_numpy(float)
        u_prev = prev[[f"u_{i}" for i in range(sc.plant.m)]].to_numpy(float)
        lo = row[[f"lo_{i}" for i in range(sc.plant.m)]].to_numpy(float)
        hi = row[[f"hi_{i}" for i in range(sc.plant.m)]].to_numpy(float)
        alloc = dynamic_allocator(sc.plant, fault, x, u_prev, lo, hi, W_p)
        vd = row[[f"vd_{i}" for i in range(sc.plant.d)]].to_numpy(float)
        out.append((int(t), alloc.region().vertices(), vd))
    return out


def plot_regions(polys, title: str, plant=None):
    """Fig. 9: one polygon per sample in the virtual-control plane, with the chosen v_d."""
    fig, ax = plt.subplots(figsize=(7, 5))
    for t, V, vd in polys:
        loop = np.vstack([V, V[:1]])
        (line,) = ax.plot(loop[:, 0], loop[:, 1], "-", label=f"t = {t}")
        ax.plot(vd[0], vd[1], "o", color=line.get_color(), ms=4)
    units = plant.virtual_units if plant is not None else ()
    ax.set_xlabel(axis_label("v1 = f_x", _unit(units, 0)))
    ax.set_ylabel(axis_label("v2 = f_y", _unit(units, 1)))
    ax.set_title(title, fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(**LEGEND)
    ax.set_aspect("equal", adjustable="datalim")
    return fig


def scenario_figures(df: pd.DataFrame, sc, out_dir: str | Path) -> list[Path]:
    """PNG per method with a ``figure`` number (``fig<N>-<key>.png``), the overlay, the workspace, Fig. 9."""
    out_dir = Path(out_dir)
    paths = []
    for mt in sc.methods:
        if mt.figure is None:
            continue
        fig = plot_method(
            df,
            sc,
            mt.key,
            f"Fig. {mt.figure} ({sc.name}): {mt.label}, from fault {mt.fault} — {verdict(df, sc, mt.key)}",
        )
        paths.append(save_figure(fig, out_dir / f"fig{mt.figure}-{mt.key}.png", dpi=100, bbox_inches="tight"))
        plt.close(fig)
    fig = plot_overlay(df, sc, title=f"{sc.name}: the methods overlaid, one panel per output")
    paths.append(save_figure(fig, out_dir / f"overlay-{sc.name}.png", dpi=100, bbox_inches="tight"))
    plt.close(fig)
    if sc.plant.motors is not None:
        fig = plot_workspace(df, sc)
        paths.append(save_figure(fig, out_dir / f"workspace-{sc.name}.png", dpi=100, bbox_inches="tight"))
        plt.close(fig)
    if sc.region:
        r = sc.region
        polys = region_polygons(df, sc, r["method"], range(int(r["from_sample"]), int(r["to_sample"]) + 1))
        fig = plot_regions(
            polys, f"Fig. {r.get('figure', '9')}: dynamic feasible regions, {r['method']}", sc.plant
        )
        paths.append(
            save_figure(fig, out_dir / f"fig{r.get('figure', '9')}-regions.png", dpi=100, bbox_inches="tight")
        )
        plt.close(fig)
    return paths
