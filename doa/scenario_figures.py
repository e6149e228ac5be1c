"""Figures of the scenario jobs, drawn from stored records (data in, figure out).

Figs. 2-4, 6-8: outputs, desired vs produced v, commands with limits; Fig. 9: the dynamic feasible regions.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from .atomic import save_figure  # noqa: E402

# ``sc`` below is a :class:`doa.scenarios.Scenario`; it is not imported, so that doa.scenarios may import
# this module without an import cycle.


def plot_method(df: pd.DataFrame, sc, key: str, title: str | None = None):
    """Plot the outputs (with reference), desired vs produced virtual control, controls with their limits."""
    plant = sc.plant
    rec = df[df.method == key]
    t = rec.time_s.to_numpy()
    fig, axes = plt.subplots(3, 1, figsize=(9, 9), sharex=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i in range(plant.k):
        axes[0].plot(t, rec[f"y_{i}"], color=colors[i], label=plant.output_names[i])
        if sc.reference.get("kind", "zero") != "zero":
            axes[0].plot(t, rec[f"w_{i}"], "--", color=colors[i], lw=0.8, label=f"w({plant.output_names[i]})")
    axes[0].set_ylabel("(a) outputs")
    for i in range(plant.d):
        axes[1].plot(t, rec[f"vd_{i}"], color=colors[i], label=f"desired v{i + 1}")
        axes[1].plot(t, rec[f"v_{i}"], ":", color=colors[i], lw=2, label=f"produced v{i + 1}")
    axes[1].set_ylabel("(b) virtual control")
    for i in range(plant.m):
        axes[2].plot(t, rec[f"u_{i}"], color=colors[i], label=plant.actuator_names[i])
        axes[2].plot(t, rec[f"lo_{i}"], "--", color=colors[i], lw=0.7)
        axes[2].plot(t, rec[f"hi_{i}"], "--", color=colors[i], lw=0.7)
    axes[2].set_ylabel("(c) controls, limits dashed")
    axes[2].set_xlabel("time (s)")
    for ev in sc.events:
        for ax in axes:
            ax.axvline(ev.t * plant.Ts, color="0.6", lw=0.6)
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, ncol=4, loc="upper right")
    final = str(rec.final_status.iloc[0])
    stop = "" if final == "solved" else f" — stopped at t = {t[-1]:.2f} s ({final})"
    axes[0].set_title(title or f"{sc.name}: {key}{stop}")
    fig.tight_layout()
    return fig


def region_polygons(df: pd.DataFrame, sc, key: str, samples) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """Dynamic feasible regions (eq. 25) of the ``dynamic-fca`` run ``key`` at the given samples.

    Rebuilt from the record (state, previous position, current bounds) with the controller's own
    :func:`doa.controllers.comparators.dynamic_allocator`.  Returns ``(t, vertices (q, 2), v_d (2,))``.
    """
    from .controllers.comparators import dynamic_allocator, rate_weight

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


def plot_regions(polys, title: str):
    """Fig. 9: one polygon per sample in the virtual-control plane, with the chosen v_d."""
    fig, ax = plt.subplots(figsize=(6, 5))
    for t, V, vd in polys:
        loop = np.vstack([V, V[:1]])
        line, = ax.plot(loop[:, 0], loop[:, 1], "-", label=f"t = {t}")
        ax.plot(vd[0], vd[1], "o", color=line.get_color(), ms=4)
    ax.set_xlabel("v1 = f_x")
    ax.set_ylabel("v2 = f_y")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_aspect("equal", adjustable="datalim")
    return fig


def scenario_figures(df: pd.DataFrame, sc, out_dir: str | Path) -> list[Path]:
    """PNG per method with a ``figure`` number (``fig<N>-<key>.png``) and the region figure."""
    out_dir = Path(out_dir)
    paths = []
    for mt in sc.methods:
        if mt.figure is None:
            continue
        fig = plot_method(df, sc, mt.key, f"Fig. {mt.figure} ({sc.name}): {mt.label}, from fault {mt.fault}"
                         + (" (then the event schedule)" if sc.events else ""))
        paths.append(save_figure(fig, out_dir / f"fig{mt.figure}-{mt.key}.png", dpi=110))
        plt.close(fig)
    if sc.region:
        r = sc.region
        polys = region_polygons(df, sc, r["method"], range(int(r["from_sample"]), int(r["to_sample"]) + 1))
        fig = plot_regions(polys, f"Fig. {r.get('figure', '9')}: dynamic feasible regions, {r['method']}")
        paths.append(save_figure(fig, out_dir / f"fig{r.get('figure', '9')}-regions.png", dpi=110))
        plt.close(fig)
    return paths
