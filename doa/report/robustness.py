"""Report section: robust domains, a bounded disturbance and a plant that differs from the model (§14).

Data in, Markdown lines out; nothing here simulates.  :func:`robustness_section` reads the sweeps of
:data:`ROBUSTNESS_JOBS` (one per plant: mimo2x5 and ADMIRE, fault ``stuck``, FCA-MPC, standard MPC and their
terminal variants, ``sphere:K`` rays) at the points

* ``disturbance_scale`` ``0`` (the nominal loop: a zero set is the undisturbed loop, bit for bit), ``0.5``
  and ``1`` of the plant's documented disturbance set (``plants/*.toml``, ``[disturbances.*]``);
* ``mismatch_A`` (the loop runs on ``mismatch_A * A``, the controllers designed on ``A``) and ``mismatch_B``
  (on ``mismatch_B * B``: every actuator that much less effective than the model says).

**Domain size** is the mean radius over the rays, ``mean r(d)`` (the volume in 14 or 5 dimensions from a
few dozen rays is dominated by one ray; the mean radius is what each direction keeps).  Its interval covers
both the bisection brackets and the sampling of directions, as the volumes of :mod:`doa.results.volume` do:
from the lower 97.5 % bound of the mean of the lower ends ``a`` to the upper 97.5 % bound of the mean of the
upper ends ``b`` (:func:`doa.results.volume.ray_brackets`; a ray whose upper end a cycle test judged has
``b = r_ncr``, whatever its status), Student-t across the RQMC replicates of the rays (or the plain Monte
Carlo error, whichever is larger).  **Relative size** is a controller's per-ray ratio ``r_s(d) / r_0(d)`` to
its own nominal radius on the same ray, averaged; its interval pairs ``a_s / b_0`` (below) with ``b_s / a_0``
(above) the same way.  **Loses least**: the design with the largest relative size at a setting; *clearly* when
its interval lies above every other design's, else *not distinguishable* from those it overlaps (the margin
printed is the gap between its lower bound and the best other upper bound, negative when they overlap).

**What is certified.**  Under a disturbance the upper end of every ray is certified (the robust NCR bound,
a run that left it, or an infeasible QP): above it some admissible sequence diverges.  The lower end is
certified (``terminal_set``) only when the robust terminal set holds at the initial state; otherwise it is
a simulation verdict (``simulated``, status ``ok_simulated``): every one of the simulated sequences (per
anti-stable mode the one pushing it outwards, the Lyapunov-adversarial one, the constant vertices, two
random vertex sequences) converged, which is not a proof for every sequence.  Under a mismatch both ends are
certified (the true loop's NCR and terminal set).  The section counts the rays of each kind.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from doa.controllers import LABELS
from doa.core.outcomes import CERTIFIED_UPPER
from doa.results.tables import markdown_table
from doa.results.volume import LEVEL, ray_brackets, replicate_of, replicates

# results key -> job file (the keys are the results files' stems)
ROBUSTNESS_JOBS = {"robustness-mimo2x5": "jobs/robustness-mimo2x5.toml",
                   "robustness-admire": "jobs/robustness-admire.toml"}
KNOBS = ("disturbance_scale", "mismatch_A", "mismatch_B")
NOMINAL = {"disturbance_scale": 0.0, "mismatch_A": 1.0, "mismatch_B": 1.0}
ORDER = ("fca", "standard", "fca-terminal", "standard-terminal")


def _t(R: int) -> float:
    from scipy.special import stdtrit

    return float(stdtrit(max(R - 1, 1), 0.5 + LEVEL / 2))


def _mean_bounds(lo_vals: np.ndarray, hi_vals: np.ndarray, rep: np.ndarray, R: int) -> tuple[float, float]:
    """``[lower bound of mean(lo_vals), upper bound of mean(hi_vals)]`` (Student-t across replicates)."""
    t = _t(R)
    out = []
    for vals, sign in ((lo_vals, -1.0), (hi_vals, 1.0)):
        if not np.all(np.isfinite(vals)):
            out.append(np.inf if sign > 0 else 0.0)
            continue
        m = np.array([vals[rep == j].mean() for j in range(R) if np.any(rep == j)])
        se = float(m.std(ddof=1) / math.sqrt(m.size)) if m.size > 1 else float("inf")
        mc = float(vals.std(ddof=1) / math.sqrt(vals.size)) if vals.size > 1 else float("inf")
        bound = float(vals.mean()) + sign * t * max(se, mc)  # the larger of the replicate and plain MC errors
        out.append(max(bound, 0.0))
    return out[0], out[1]


def setting_label(row: dict) -> str:
    """Return the words of one point: ``nominal``, ``disturbance × 0.5``, ``A × 1.02`` ..."""
    parts = []
    if row["disturbance_scale"]:
        parts.append(f"disturbance × {row['disturbance_scale']:g}")
    if row["mismatch_A"] != 1.0:
        parts.append(f"A_true = {row['mismatch_A']:g} A")
    if row["mismatch_B"] != 1.0:
        parts.append(f"B_true = {row['mismatch_B']:g} B")
    return ", ".join(parts) or "nominal"


def _rays(df: pd.DataFrame) -> tuple[np.ndarray, int]:
    spec = str((df.attrs.get("config") or {}).get("rays", ""))
    ray = df.ray.to_numpy(np.int64)
    if spec.startswith("sphere:"):
        K = int(spec.split(":")[1])
        return replicate_of(ray, K), replicates(K)
    return np.arange(ray.size), ray.size


def robustness_table(df: pd.DataFrame) -> pd.DataFrame:
    """One row per (setting, controller): mean radius and relative size with intervals, and the verdicts."""
    df = df.copy()
    for k, v in NOMINAL.items():
        df[k] = df[k].fillna(v).astype(float) if k in df else v
    rep_all, R = _rays(df)
    df["_rep"] = rep_all
    a, b = ray_brackets(df.status.to_numpy(), df.r_lo.to_numpy(float), df.r_hi.to_numpy(float),
                        df.r_ncr.to_numpy(float))
    upper = df.decided_by.astype(str).str.partition("/")[2].to_numpy()
    # an ok_simulated ray whose r_hi a cycle test judged: only r_ncr bounds it (ray_brackets trusts r_hi)
    heuristic = df.status.isin(("ok", "ok_simulated")).to_numpy() & ~np.isin(upper, CERTIFIED_UPPER)
    df["_a"], df["_b"] = a, np.where(heuristic, np.maximum(a, df.r_ncr.to_numpy(float)), b)
    keys = list(dict.fromkeys(zip(*(df[k] for k in KNOBS), strict=True)))  # the job's point order
    rows = []
    for (fault, ctl), g in df.groupby(["fault", "controller"], sort=False):
        nom = g[np.all([g[k] == v for k, v in NOMINAL.items()], axis=0)].set_index("ray")
        for key, s in g.groupby(list(KNOBS), sort=False):
            s = s.set_index("ray")
            s = s.loc[s.index.intersection(nom.index)]  # the rays this design has at both settings
            n0 = nom.loc[s.index]
            rep = s["_rep"].to_numpy()
            lo, hi = _mean_bounds(s["_a"].to_numpy(), s["_b"].to_numpy(), rep, R)
            ok0 = n0["_a"].to_numpy() > 0
            with np.errstate(divide="ignore", invalid="ignore"):
                rel = s["_a"].to_numpy()[ok0] / n0["_a"].to_numpy()[ok0]
                rlo = s["_a"].to_numpy()[ok0] / n0["_b"].to_numpy()[ok0]
                rhi = s["_b"].to_numpy()[ok0] / n0["_a"].to_numpy()[ok0]
            rel_lo, rel_hi = _mean_bounds(rlo, rhi, rep[ok0], R) if ok0.sum() > 1 else (np.nan, np.nan)
            lower = s.decided_by.astype(str).str.partition("/")[0]
            point = dict(zip(KNOBS, key, strict=True))
            rows.append({"setting": setting_label(point), "_point": keys.index(tuple(key)), **point,
                         "fault": fault, "controller": ctl,
                         "rays": len(s), "mean_r": float(s["_a"].mean()), "mean_r_lo": lo, "mean_r_hi": hi,
                         "relative": float(rel.mean()) if rel.size else np.nan, "relative_lo": rel_lo,
                         "relative_hi": rel_hi, "certified": int((lower == "terminal_set").sum()),
                         "simulated": int((lower == "simulated").sum()),
                         "other": int(len(s) - (lower == "terminal_set").sum()
                                      - (lower == "simulated").sum()),
                         "ray_s": float(s.wall_s.sum())})
    out = pd.DataFrame(rows)
    order = {c: i for i, c in enumerate(ORDER)}
    out["_c"] = out.controller.map(lambda c: order.get(c, len(order)))
    return out.sort_values(["_point", "_c"]).drop(columns=["_point", "_c"]).reset_index(drop=True)


def least_loss(table: pd.DataFrame) -> pd.DataFrame:
    """Per non-nominal setting: the design whose relative size is largest, by what margin; FCA vs standard."""
    rows = []
    for setting, g in table.groupby("setting", sort=False):
        if setting == "nominal" or g.relative.isna().all():
            continue
        g = g.sort_values("relative", ascending=False)
        best, rest = g.iloc[0], g.iloc[1:]
        gap = float(best.relative_lo - rest.relative_hi.max()) if len(rest) else np.nan
        overlap = [LABELS.get(c, c) for c, h in zip(rest.controller, rest.relative_hi, strict=True)
                   if h >= best.relative_lo]
        verdict = "clearly" if not overlap else "not distinguishable from " + ", ".join(overlap)
        row = {"setting": setting, "loses least": LABELS.get(best.controller, best.controller),
               "relative size": f"{best.relative:.3f} [{best.relative_lo:.3f}, {best.relative_hi:.3f}]",
               "margin (its lower − best other upper)": f"{gap:+.3f}", "verdict": verdict}
        by = g.set_index("controller")
        if {"fca", "standard"} <= set(by.index):
            f, s_ = by.loc["fca"], by.loc["standard"]
            row["FCA-MPC vs standard MPC"] = f"{f.relative:.3f} vs {s_.relative:.3f}"
            row["FCA vs standard"] = ("FCA-MPC loses less" if f.relative_lo > s_.relative_hi else
                                      "standard MPC loses less" if s_.relative_lo > f.relative_hi else
                                      "not distinguishable")
        rows.append(row)
    return pd.DataFrame(rows)


def _cells(table: pd.DataFrame) -> pd.DataFrame:
    """Return the table as printed: one row per setting, a column per controller."""
    out = []
    for setting, g in table.groupby("setting", sort=False):
        row = {"setting": setting}
        for _, r in g.iterrows():
            rel = "" if setting == "nominal" else \
                f"; ×{r.relative:.3f} [{r.relative_lo:.3f}, {r.relative_hi:.3f}]"
            row[LABELS.get(r.controller, r.controller)] = \
                f"{r.mean_r:.4g} [{r.mean_r_lo:.4g}, {r.mean_r_hi:.4g}]{rel} ({_kinds(r)})"
        out.append(row)
    return pd.DataFrame(out)


def _kinds(r) -> str:
    parts = []
    if r.certified:
        parts.append(f"{r.certified} cert.")
    if r.simulated:
        parts.append(f"{r.simulated} sim.")
    if r.other:
        parts.append(f"{r.other} r_lo = 0")
    return ", ".join(parts)


def robustness_tables(paths: dict) -> dict[str, tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]]:
    """Per robustness sweep found in ``paths``: (its table, the printed cells, the least-loss table)."""
    from doa.sweep.sweeps import read_sweep

    out = {}
    for key in ROBUSTNESS_JOBS:
        if key in paths and Path(paths[key]).is_file():
            t = robustness_table(read_sweep(paths[key]))
            out[key] = (t, _cells(t), least_loss(t))
    return out


def robustness_section(paths: dict, figdir: Path | None = None, rel=None) -> list[str]:
    """Return the report's robustness section (module docstring): tables and plain words, no figure."""
    L = [
        "## Beyond the paper: robust domains (disturbance, model mismatch, terminal ingredients)",
        "",
        "Each design's domain of attraction when a bounded disturbance acts on the plant "
        "(`x+ = A x + B_v (v + "
        "w)`, `w` in the plant file's box scaled by `disturbance_scale`) or when the loop runs on a plant "
        "other than the model (`mismatch_A`: `A_true = s A`; `mismatch_B`: `B_true = s B`), for FCA-MPC, "
        "standard MPC and their terminal variants (LQ terminal cost and maximal admissible set; their "
        "domain is their feasible set), fault `stuck` "
        "(FCA-MPC and standard MPC are LQ-equivalent fault-free, "
        "§2).  Jobs: " + ", ".join(f"`{j}`" for j in ROBUSTNESS_JOBS.values()) + ".  Cells: mean radius "
        "over the rays [95 % interval covering the brackets and the sampling of directions]; off the "
        "nominal row, the mean per-ray size relative to the same design's nominal radius ×[interval]; and "
        "how the lower ends were decided (cert.: the terminal set certified convergence; sim.: convergence "
        "seen by simulating disturbance sequences only).  docs/theory.md §14 derives the certificates.",
        "",
        "**What is certified, what is simulated.**  Upper ends are certified in every row (the robust "
        "null-controllable region of the true plant, a run that left it, or an infeasible terminal QP): "
        "beyond them some admissible disturbance sequence, or the true plant itself, takes the state away.  "
        "Under a mismatch the lower ends are certified too (the terminal set of the true closed loop).  "
        "Under a disturbance a lower end is certified only when the robust terminal set holds at the "
        "initial state; everywhere else it rests on the sequences simulated (per anti-stable mode the one "
        "pushing it outwards, the Lyapunov-adversarial one, the constant vertices and two random vertex "
        "sequences): no other sequence is proved to converge, so those rays are `ok_simulated`.",
        "",
    ]
    tables = robustness_tables(paths)
    if not tables:
        return L + ["(robustness results not found: run " + ", ".join(ROBUSTNESS_JOBS.values()) + ")", ""]
    for key, (t, cells, loss) in tables.items():
        plant = key.removeprefix("robustness-")
        L += [f"### {plant}", "", f"{int(t.rays.iloc[0])} rays per design and setting; ray search time "
              f"{t.ray_s.sum():.0f} s in all (sum over rays, one core each).", "", markdown_table(cells),
              "", "Which design loses least:", "",
              markdown_table(loss) if len(loss) else "(one setting only)", ""]
    return L


__all__ = ["KNOBS", "ROBUSTNESS_JOBS", "least_loss", "robustness_section", "robustness_table",
           "robustness_tables", "setting_label"]
