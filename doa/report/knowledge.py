"""Report section: late, wrong and approximate information (detection delay, effectiveness, solver budget).

Data in, Markdown lines and figures out; nothing here simulates.  :func:`knowledge_section` reads the results
of the sweeps in :data:`KNOWLEDGE_JOBS` and states, from their numbers:

* whether FCA-MPC's domain of attraction degrades more or less gracefully than standard MPC's when the
  fault is detected late (``detection_delay``) or not at all (``believed = "none"`` while an actuator has
  lost effectiveness), per plant;
* whether there is a solver budget (``max_iter``) at which FCA-MPC's domain is larger than standard MPC's.

**Relative domain size** (:func:`relative_size`): a controller's domain at a swept value over its own domain
at the reference value (no delay, gain 1, exact knowledge, exact solves), on the same rays.  Grid rays: the
ratio of the projected areas (:func:`doa.results.metrics.polygon_area`) through the rays capped at neither
value (no bound).  Sphere rays: the geometric-mean volume ratio ``exp(n mean(log(r / r_ref)))`` over the rays
with a radius at both values (:func:`doa.results.metrics.radius`; simulation-only verdicts ``ok_simulated``
count as radii here), with a paired bootstrap interval; it equals the volume ratio when the domain shrinks by
the same factor along every ray, and unlike the plain volume ratio (:func:`doa.results.metrics.volume_ratio`,
also tabulated), whose mean of ``r^n`` is dominated by the one or two longest of a few dozen rays, it measures
the typical ray.  FCA-MPC **degrades more gracefully** at a value when its relative size exceeds standard
MPC's by more than :data:`SAME` (relative) and, for sphere rays, the two intervals do not overlap; less
gracefully in the mirror case; otherwise the two are indistinguishable there.  Over the swept values: "more"
when it is more at some value and less at none, "less" in the mirror case, "as" when indistinguishable
everywhere, else "neither uniformly".  FCA-MPC's domain is **larger** than standard MPC's at a budget when the
FCA / standard ratio (:func:`doa.results.metrics.summarize`'s ``area_fca_over_standard`` or
``fca_over_standard``) exceeds ``1 + SAME`` (sphere: and its lower bound exceeds 1).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from doa.controllers import LABELS
from doa.results.metrics import (
    LEVEL,
    N_BOOT,
    fraction_greater,
    plane_outputs,
    polygon_area,
    radius,
    summarize,
    volume_ratio,
)
from doa.results.tables import markdown_table

# results key -> job file (the keys are the results files' stems)
KNOWLEDGE_JOBS = {"delay-sweep": "jobs/delay-sweep.toml",
                  "delay-sweep-admire": "jobs/delay-sweep-admire.toml",
                  "effectiveness-sweep": "jobs/effectiveness-sweep.toml",
                  "effectiveness-sweep-admire": "jobs/effectiveness-sweep-admire.toml",
                  "budget-sweep": "jobs/budget-sweep.toml"}
SAME = 0.02  # relative sizes within 2 % of each other are indistinguishable (grid rays have no interval)
AXIS_LABELS = {"detection_delay": "detection delay K (samples)", "effectiveness": "effectiveness gain k",
               "max_iter": "QP iterations per sample (max_iter)"}
RADIAL = ("ok", "capped", "ok_simulated")  # statuses with a radius along the ray (capped: inf)


def _radius(part: pd.DataFrame) -> np.ndarray:
    """:func:`doa.results.metrics.radius`, with simulation-only verdicts (solver budgets) as radii too."""
    sim = part.status.to_numpy() == "ok_simulated"
    return np.where(sim, part.r_lo.to_numpy(float), radius(part))


def _is_grid(df: pd.DataFrame) -> bool:
    return not str((df.attrs.get("config") or {}).get("rays", "")).startswith("sphere") and \
        bool(np.isfinite(df.theta).all())


def _pair_size(a: pd.DataFrame, b: pd.DataFrame, grid: bool, n: int, cols: list[str]) -> dict:
    """Return size(a) / size(b) on the same rays (sorted by ray): ``rel``, its interval and ``vol``."""
    ra, rb = _radius(a), _radius(b)
    keep = np.isfinite(ra) & np.isfinite(rb)  # NaN (no radius) or capped (inf): left out
    if grid:
        rays = a.ray.to_numpy()[keep]
        area_b = polygon_area(b[b.ray.isin(rays)], cols)
        value = polygon_area(a[a.ray.isin(rays)], cols) / area_b if area_b > 0 else math.nan
        return {"rel": value, "rel_lo": math.nan, "rel_hi": math.nan, "vol": math.nan}
    keep &= (ra > 0) & (rb > 0)
    lr = n * np.log(ra[keep] / rb[keep])
    if lr.size == 0:
        return {"rel": math.nan, "rel_lo": math.nan, "rel_hi": math.nan, "vol": math.nan}
    boot = np.random.default_rng(0).integers(0, lr.size, size=(N_BOOT, lr.size))
    lo, hi = np.quantile(np.exp(lr[boot].mean(axis=1)), [(1 - LEVEL) / 2, (1 + LEVEL) / 2])
    return {"rel": float(np.exp(lr.mean())), "rel_lo": float(lo), "rel_hi": float(hi),
            "vol": volume_ratio(ra, rb, n).value}


def relative_size(df: pd.DataFrame, param: str, ref, by: tuple[str, ...] = ()) -> pd.DataFrame:
    """Each controller's domain at every value of ``param`` over its domain at ``param == ref``.

    One row per (fault, ``by``..., value, controller) with ``rel``, ``rel_lo``, ``rel_hi`` (NaN for grid
    rays) and, for sphere rays, the plain volume ratio ``vol``; rows are grouped by ``by`` (e.g. the
    belief) so that each is compared with the reference of its own group.
    """
    grid = _is_grid(df)
    n = sum(1 for c in df.columns if c.startswith("d_"))
    i, j = plane_outputs(df)
    cols = [f"y_{i}", f"y_{j}"]
    recs = []
    for key, grp in df.groupby(["fault", *by, "controller"], sort=False, dropna=False):
        base = grp[grp[param] == ref].sort_values("ray")
        for value, part in grp.groupby(param, sort=False, dropna=False):
            part = part.sort_values("ray")
            if len(base) == 0 or not np.array_equal(part.ray.to_numpy(), base.ray.to_numpy()):
                continue
            recs.append({**dict(zip(["fault", *by, "controller"], key, strict=True)), param: value,
                         **_pair_size(part, base, grid, n, cols)})
    return pd.DataFrame(recs)


def _compare(f: pd.Series, s: pd.Series) -> str:
    """``more``/``less``/``same``: FCA-MPC's relative size ``f`` against standard MPC's ``s`` at one value."""
    if not (np.isfinite(f.rel) and np.isfinite(s.rel)):
        return "unknown"
    band = np.isfinite(f.rel_lo) and np.isfinite(s.rel_lo)
    if f.rel > s.rel * (1 + SAME) and (not band or f.rel_lo > s.rel_hi):
        return "more"
    if s.rel > f.rel * (1 + SAME) and (not band or s.rel_lo > f.rel_hi):
        return "less"
    return "same"


def graceful(rel: pd.DataFrame, param: str, ref) -> tuple[str, list[tuple]]:
    """Verdict over the swept values of one group: ``(word, [(value, rel_fca, rel_std, cmp)...])``."""
    rows = []
    for value, grp in rel[rel[param] != ref].groupby(param, sort=False):
        by = {r.controller: r for r in grp.itertuples()}
        if "fca" in by and "standard" in by:
            rows.append((value, by["fca"].rel, by["standard"].rel, _compare(by["fca"], by["standard"])))
    cmps = [r[3] for r in rows]
    if "more" in cmps and "less" not in cmps:
        word = "more gracefully than"
    elif "less" in cmps and "more" not in cmps:
        word = "less gracefully than"
    elif cmps and all(c == "same" for c in cmps):
        word = "as gracefully as"
    else:
        word = "neither uniformly more nor less gracefully than"
    return word, rows


def _fmt(v) -> str:
    return "–" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{v:.3g}"


def _points(rows: list[tuple], param: str) -> str:
    return "; ".join(f"{param} = {v}: {_fmt(f)} vs {_fmt(s)}" for v, f, s, _ in rows)


def _rel_table(rel: pd.DataFrame, param: str, by: tuple[str, ...]) -> str:
    wide = rel.pivot_table(index=[*by, param], columns="controller",
                           values=["rel", "rel_lo", "rel_hi", "vol"], sort=False, dropna=False)
    out = pd.DataFrame(index=wide.index)
    for c in ("fca", "standard"):
        if ("rel", c) in wide:
            out[f"{LABELS[c]} rel. size"] = wide[("rel", c)]
            if wide[("rel_lo", c)].notna().any():
                pairs = zip(wide[("rel_lo", c)], wide[("rel_hi", c)], strict=True)
                out[f"{LABELS[c]} 95 % interval"] = [f"{_fmt(a)} – {_fmt(b)}" for a, b in pairs]
                out[f"{LABELS[c]} volume ratio"] = wide[("vol", c)]
    return markdown_table(out.reset_index())


def _figures(df: pd.DataFrame, figdir: Path, rel) -> list[str]:
    from doa.sweep.figures import write_sweep_figures

    return [f"![{p.stem}]({rel(p)})" for p in write_sweep_figures(df, figdir) if p.suffix == ".png"] + [""]


def _read(paths: dict, key: str) -> pd.DataFrame | None:
    from doa.sweep.sweeps import read_sweep

    if key not in paths or not Path(paths[key]).is_file():
        return None
    df = read_sweep(paths[key])
    df.attrs["path"] = str(paths[key])  # figures are named after the results file
    return df


def plot_relative(rel: pd.DataFrame, param: str, lines: tuple[str, ...], title: str, path: Path) -> Path:
    """Relative domain size against ``param``: one panel per fault, one line per controller and ``lines``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from doa.core.atomic import save_figure

    faults = list(dict.fromkeys(rel.fault))
    fig, axes = plt.subplots(1, len(faults), figsize=(5 * len(faults), 3.6), squeeze=False)
    order = list(dict.fromkeys(rel[param]))
    numeric = pd.to_numeric(pd.Series(order), errors="coerce").notna().all()
    for ax, fault in zip(axes.flat, faults, strict=True):
        for key, line in rel[rel.fault == fault].groupby(["controller", *lines], sort=False):
            x = line[param].to_numpy(float) if numeric else np.array([order.index(v) for v in line[param]])
            idx = np.argsort(x)
            label = " / ".join([LABELS.get(key[0], key[0]), *(f"{n} {v}" for n, v in zip(lines, key[1:],
                                                                                         strict=True))])
            (h,) = ax.plot(x[idx], line.rel.to_numpy(float)[idx], "-o", ms=3, label=label)
            if line.rel_lo.notna().any():
                ax.fill_between(x[idx], line.rel_lo.to_numpy(float)[idx], line.rel_hi.to_numpy(float)[idx],
                                color=h.get_color(), alpha=0.2, lw=0)
        if not numeric:
            ax.set_xticks(range(len(order)), [str(v) for v in order])
        ax.axhline(1.0, color="k", lw=0.8, ls=":")
        ax.set_title(f"{title}: {fault}", fontsize=10)
        ax.set_xlabel(AXIS_LABELS.get(param, param))
        ax.set_ylabel("domain / domain at the reference")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    out = save_figure(fig, path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return out


def _describe(df: pd.DataFrame) -> str:
    cfg = df.attrs.get("config") or {}
    return f"`{df.attrs.get('path', '')}`: {df.plant.iloc[0]}, {cfg.get('rays', '?')} rays"


def _ratio_col(table: pd.DataFrame) -> str:
    return "area_fca_over_standard" if "area_fca_over_standard" in table else "fca_over_standard"


def _fca_rows(df: pd.DataFrame, cols: list[str]) -> str:
    table = summarize(df, df.attrs.get("infeasible"))
    keep = [c for c in cols if c in table.columns]
    return markdown_table(table[table.controller == "fca"][keep])


def delay_lines(df: pd.DataFrame, key: str, figdir: Path, rel) -> list[str]:
    """Relative domain size against the detection delay and the verdict, per fault of one plant."""
    plant = df.plant.iloc[0]
    sizes = relative_size(df, "detection_delay", 0)
    L = [f"**Detection delay on {plant}** ({_describe(df)}): each controller's domain at delay K over its "
         "domain at K = 0.", "", _rel_table(sizes, "detection_delay", ("fault",)),
         "FCA-MPC against standard MPC at each delay (summary of `doa.results.metrics`, FCA rows):", "",
         _fca_rows(df, ["detection_delay", "fault", "area_fca_over_standard", "fca_over_standard",
                        "fca_over_standard_lo", "fca_over_standard_hi", "frac_fca_gt_standard"])]
    for fault, grp in sizes.groupby("fault", sort=False):
        word, rows = graceful(grp, "detection_delay", 0)
        if not rows:
            continue
        K, f, s, _ = rows[-1]
        L += [f"Measured: on {plant} with the `{fault}` fault, FCA-MPC's domain degrades {word} standard "
              f"MPC's when the fault is detected late: at K = {K} samples FCA-MPC's domain is {_fmt(f)} "
              f"times its size at K = 0 and standard MPC's {_fmt(s)} times (relative sizes FCA-MPC vs "
              f"standard MPC: {_points(rows, 'K')}).", ""]
    path = plot_relative(sizes, "detection_delay", (), f"{plant}, detection delay",
                         figdir / f"{key}-relative.png")
    return L + [f"![{key} relative size]({rel(path)})", ""] + _figures(df, figdir, rel)


def effectiveness_lines(df: pd.DataFrame, key: str, figdir: Path, rel) -> list[str]:
    """Relative domain size against one actuator's effectiveness, known and not detected."""
    plant = df.plant.iloc[0]
    by = ("believed",) if "believed" in df.attrs.get("sweep_params", []) else ()
    sizes = relative_size(df, "effectiveness", 1.0, by)
    L = [f"**Loss of effectiveness on {plant}** ({_describe(df)}): each controller's domain at gain k over "
         "its domain at k = 1, for a controller designed for the true gain (`believed` the true fault) and "
         "for one designed for the healthy plant (`believed = none`: the loss is not detected).", "",
         _rel_table(sizes, "effectiveness", ("fault", *by)),
         "FCA-MPC against standard MPC (FCA rows):", "",
         _fca_rows(df, ["effectiveness", "believed", "fault", "area_fca_over_standard", "fca_over_standard",
                        "fca_over_standard_lo", "fca_over_standard_hi", "frac_fca_gt_standard"])]
    for gkey, grp in sizes.groupby(["fault", *by], sort=False):
        fault, belief = gkey[0], (gkey[1] if by else gkey[0])
        word, rows = graceful(grp, "effectiveness", 1.0)
        if not rows:
            continue
        k, f, s, _ = min(rows, key=lambda r: r[0])
        knows = "designed for the true gain" if belief == fault else f"designed for `{belief}`"
        L += [f"Measured: on {plant} (`{fault}`, controllers {knows}), FCA-MPC's domain degrades {word} "
              f"standard MPC's as the gain falls: at k = {k:g} FCA-MPC's domain is {_fmt(f)} times its size "
              f"at k = 1 and standard MPC's {_fmt(s)} times ({_points(rows, 'k')}).", ""]
    if by:
        L += _unaware_lines(df, plant)
    path = plot_relative(sizes, "effectiveness", by, f"{plant}, effectiveness",
                         figdir / f"{key}-relative.png")
    return L + [f"![{key} relative size]({rel(path)})", ""] + _figures(df, figdir, rel)


def _unaware_lines(df: pd.DataFrame, plant: str) -> list[str]:
    """State the cost of an undetected loss: the domain with ``believed = none`` over the one that knows."""
    L = []
    for fault in dict.fromkeys(df.fault):
        part = df[df.fault == fault]
        if not {fault, "none"} <= set(part.believed):
            continue
        cost = relative_size(part, "believed", fault, ("effectiveness",))
        cost = cost[cost.believed == "none"]
        word, rows = graceful(cost, "effectiveness", 1.0)
        if not rows:
            continue
        k, f, s, _ = min(rows, key=lambda r: r[0])
        L += [f"Measured: not detecting the loss (`believed = none`) on {plant} gives FCA-MPC "
              f"{_fmt(f)} times and standard MPC {_fmt(s)} times the domain each has when it knows the gain, "
              f"at k = {k:g}; over the gains, FCA-MPC copes with the wrong information {word} standard MPC "
              f"({_points(rows, 'k')}).", ""]
    return L


def _ray_fraction(df: pd.DataFrame, tol: float) -> pd.DataFrame:
    """Per (max_iter, fault): fraction of rays where FCA-MPC's radius exceeds standard MPC's (1 + tol)."""
    recs = []
    for (b, fault), grp in df.groupby(["max_iter", "fault"], sort=False):
        f = grp[grp.controller == "fca"].sort_values("ray")
        s = grp[grp.controller == "standard"].sort_values("ray")
        if len(f) and np.array_equal(f.ray.to_numpy(), s.ray.to_numpy()):
            est = fraction_greater(_radius(f), _radius(s), rel=tol)
            recs.append({"max_iter": b, "fault": fault, "rays_fca_larger": est.value, "lo": est.lo,
                         "hi": est.hi, "rays": est.n})
    return pd.DataFrame(recs)


def budget_lines(df: pd.DataFrame, key: str, figdir: Path, rel) -> list[str]:
    """Whether FCA-MPC's domain is larger than standard MPC's at any solver budget."""
    plant = df.plant.iloc[0]
    table = summarize(df, df.attrs.get("infeasible"))
    col = _ratio_col(table)
    tol = float((df.attrs.get("config") or {}).get("tol", 1e-3))
    frac = _ray_fraction(df, tol)
    fca = table[table.controller == "fca"][[c for c in ("max_iter", "fault", col, f"{col}_lo", f"{col}_hi")
                                            if c in table.columns]]
    merged = fca.merge(frac, on=["max_iter", "fault"], how="left")
    sizes = relative_size(df, "max_iter", "exact")
    L = [f"**Solver budget on {plant}** ({_describe(df)}): at most `max_iter` piqp iterations per sample, "
         "the move taken from the unfinished iterate projected onto the admissible set; budgeted verdicts "
         "are simulation-only (`ok_simulated`).  FCA / standard domain ratio and the fraction of rays where "
         "FCA-MPC's radius is larger (Wilson interval):", "", markdown_table(merged),
         "Each controller's domain at a budget over its domain with exact solves:", "",
         _rel_table(sizes, "max_iter", ("fault",))]
    for fault, grp in merged.groupby("fault", sort=False):
        ratio = grp[col].astype(float)
        band = grp[f"{col}_lo"].astype(float) if f"{col}_lo" in grp else pd.Series(np.nan, index=grp.index)
        larger = grp[(ratio > 1 + SAME) & ~(band <= 1)]
        budgets = ", ".join(str(b) for b in grp.max_iter)
        if len(larger):
            verdict = (f"FCA-MPC's domain is larger than standard MPC's at max_iter = "
                       f"{', '.join(str(b) for b in larger.max_iter)} (FCA / standard "
                       f"{', '.join(_fmt(v) for v in larger[col])})")
        else:
            verdict = (f"at no budget measured ({budgets}) is FCA-MPC's domain larger than standard "
                       f"MPC's: the FCA / standard ratio stays between {_fmt(ratio.min())} and "
                       f"{_fmt(ratio.max())}")
        wins = grp.rays_fca_larger.to_numpy(float)
        if np.nanmax(wins) > 0:
            best = int(np.nanargmax(wins))
            per_ray = (f"per ray, FCA-MPC's radius is the larger on at most {_fmt(100 * wins[best])} % of "
                       f"the rays (max_iter = {grp.max_iter.iloc[best]})")
        else:
            per_ray = f"per ray, FCA-MPC's radius is the larger on none of the {int(grp.rays.max())} rays " \
                      "at any budget"
        L += [f"Measured: on {plant} with the `{fault}` fault, {verdict}; {per_ray}.", ""]
    path = plot_relative(sizes, "max_iter", (), f"{plant}, solver budget", figdir / f"{key}-relative.png")
    return L + [f"![{key} relative size]({rel(path)})", ""] + _figures(df, figdir, rel)


def knowledge_section(paths: dict, figdir: Path, rel) -> list[str]:
    """Beyond the paper: late or wrong fault information and real-time solver budgets, from the sweeps.

    ``paths`` maps the keys of :data:`KNOWLEDGE_JOBS` to results files (missing keys are skipped),
    ``figdir`` is where the figures go and ``rel(path)`` turns a figure path into the report's link.
    """
    figdir = Path(figdir)
    L = ["## Beyond the paper: late or wrong fault information and solver budgets", "",
         "The paper gives each controller instant, exact knowledge of the fault and exact QP solutions.  "
         "These sweeps relax both (docs/theory.md §11).  A relative domain size is a controller's domain "
         "over its own domain at the reference point on the same rays (projected area for grid rays, volume "
         "with a bootstrap interval for sphere rays: the geometric-mean volume ratio, the volume ratio of "
         "the typical ray; the plain volume ratio is tabulated too, but with a few dozen rays its mean of "
         f"r^n is decided by one or two rays); sizes within {100 * SAME:g} % (or overlapping intervals) "
         "are called indistinguishable.", ""]
    builders = (("delay-sweep", delay_lines), ("delay-sweep-admire", delay_lines),
                ("effectiveness-sweep", effectiveness_lines),
                ("effectiveness-sweep-admire", effectiveness_lines),
                ("budget-sweep", budget_lines))
    for key, build in builders:
        df = _read(paths, key)
        if df is not None and len(df):
            L += build(df, key, figdir, rel)
    return L


__all__ = ["KNOWLEDGE_JOBS", "SAME", "relative_size", "graceful", "plot_relative", "delay_lines",
           "effectiveness_lines", "budget_lines", "knowledge_section"]
