"""The sections of ``reports/REPORT.md`` (data in, Markdown lines out; figures through the atomic writer).

Each function takes what :func:`doa.report.build.gather` read and returns the lines of one section.  The
Tables 1-3 of Example 1 keep the paper's point and gain a margin column (:func:`table_margins`); Example 3
shows Figs. 10-12 as the paper made them (projection of state-space rays) beside the C⁺ slice, with areas with
and without capped rays, the matched-weight FCA-MPC and the homogeneity check of ``tighter``; the validation
section runs the dense radial scans and the exact NCR check of :mod:`doa.estimator.validation` at report time.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from doa.report.claims import Margins, fmt, interval_text, range_text
from doa.results.tables import markdown_table

REPO = Path(__file__).resolve().parents[2]
PAPER_FIGURES = {
    "2": "MPC without control allocation: stability and acceptable performance in every mode; tighter "
    "range and sticking increase settling time and over/undershoots.",
    "3": "Constrained MPC with FCA: handles fault-free and faulty modes, with somewhat larger transients "
    "than the conventional MPC.",
    "4": "Unconstrained MPC with QP: (a) instability after t = 50 s when an actuator sticks; (b) visible "
    "difference between desired and generated virtual control.",
    "6": "Unconstrained MPC with dynamic QP (eq. 32): output tracking is done; (b) discrepancies between "
    "desired and actual virtual control; (c) time-varying limits.",
    "7": "Dynamic FCA-MPC (eq. 32): transient response improved over Fig. 6; no mismatch between desired "
    "and actual virtual control.",
    "8": "Dynamic FCA-MPC (eq. 33): stability maintained, only slight degradation compared with eq. 32.",
    "8b": "(no figure in the paper) Unconstrained MPC with dynamic QP under eq. 33: the paper says it is "
    "unstable.",
    "9": "Dynamic feasible region of the second scenario (eq. 33) at samples 20 <= t <= 24.",
}
CERTIFIED = {"standard": "standard", "fca": "fca", "qp": "unconstrained"}  # scenario key -> controller


def _readme_text(readme: Path | None) -> str:
    """Return the README: the clone's file, or (installed from a wheel) the package's long description."""
    readme = REPO / "README.md" if readme is None else Path(readme)
    if readme.is_file():
        return readme.read_text()
    from importlib.metadata import PackageNotFoundError, metadata

    try:
        text = metadata("doa").get_payload() or metadata("doa").get("Description", "")
    except PackageNotFoundError:
        text = ""
    if "## Assumptions" not in text:
        from doa.core.errors import DoaError

        raise DoaError(f"{readme}: README not found (nor in the installed package's metadata); the report "
                       "quotes its Assumptions table")
    return text


def assumptions_table(readme: Path | None = None) -> str:
    """Return the README's "Assumptions" table, verbatim (from the package metadata when installed)."""
    lines = _readme_text(readme).splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith("## Assumptions"))
    rows = []
    for ln in lines[start + 1 :]:
        if ln.startswith("## "):
            break
        if ln.startswith("|"):
            rows.append(ln)
    return "\n".join(rows) + "\n"


def volume_ratios() -> pd.DataFrame:
    """Compute vol(feasible region) / vol(attainable set) per plant and fault at the nominal B.

    QCAT's ``vview`` figure: the static pseudo-inverse allocator with the plant's W_p.
    """
    from doa.controllers.allocation import build_allocator
    from doa.core.errors import DoaError
    from doa.plant.model import load_plant

    recs = []
    for name in ("admire", "mimo2x5", "planar_robot"):
        plant = load_plant(name)
        for fault in plant.faults.values():
            try:
                alloc = build_allocator(plant.B, fault, plant.defaults.W_p, check_origin=False)
                ratio = alloc.volume_ratio()
            except DoaError as exc:
                ratio, note = math.nan, str(exc)
            else:
                note = ""
            recs.append(
                {
                    "plant": name,
                    "fault": fault.name,
                    "d": plant.d,
                    "m": plant.m,
                    "W_p": "plant's (I)",
                    "ratio": ratio,
                    "note": note or fault.description,
                }
            )
    return pd.DataFrame(recs)


def table_margins(mg: Margins, table: str, key: str) -> str:
    """Return the margin column of Tables 1-3 for one method: where its verdict at the point keeps holding."""
    ctl = CERTIFIED.get(key, key)
    if table == "1":
        items = [
            ("scenario", mg.get("x0-scale-fault-free-segment", key)),
            ("fixed fault", mg.get("x0-scale", ctl, condition="fault-free")),
        ]
    elif table == "2":
        items = [
            ("scenario", mg.get("x0-scale-per-segment", key)),
            ("", mg.get("tighter-fraction", key)),
            ("fixed fault", mg.get("x0-scale", ctl, condition="tighter")),
        ]
    else:
        pos = (
            mg.get("stuck5-position", key, seek="largest"),
            mg.get("stuck5-position", key, seek="smallest"),
        )
        items = [
            ("scenario", mg.get("stick-time", key)),
            ("fixed −5°", mg.get("x0-scale", ctl, condition="stuck -5°")),
        ]
        text = "; ".join(f"{k + ': ' if k else ''}{range_text(r)}" for k, r in items if r is not None)
        return text + (
            f"; stuck from 50 s at {interval_text(pos)}" if any(p is not None for p in pos) else ""
        )
    return "; ".join(f"{k + ': ' if k else ''}{range_text(r)}" for k, r in items if r is not None) or "–"


def _table_md(tab: pd.DataFrame, mg: Margins | None = None, table: str | None = None) -> str:
    out = tab.copy()
    out["J_s (ours)"] = [
        fmt(j) if not math.isnan(j) else (f"{fmt(jp)} (run stopped)" if not math.isnan(jp) else "–")
        for j, jp in zip(out.J_s, out.J_s_partial, strict=True)
    ]
    out["paper J_s"] = [fmt(v) for v in out.paper_J_s]
    out["paper time (µs)"] = [fmt(v * 1e6 if isinstance(v, float) else v) for v in out.paper_time_s]
    cols = [
        "method",
        "J_s (ours)",
        "paper J_s",
        "stability",
        "max_v_discrepancy",
        "median_us",
        "p95_us",
        "paper time (µs)",
    ]
    if mg is not None:
        out["margin (stable while)"] = [table_margins(mg, table, k) for k in out.key]
        cols.append("margin (stable while)")
    out = out[cols].rename(
        columns={
            "max_v_discrepancy": "max ‖v_d − B u‖∞",
            "median_us": "time median (µs)",
            "p95_us": "time p95 (µs)",
        }
    )
    return markdown_table(out)


def _scales_table(tables: dict, segs, label: str) -> str:
    """J_s and stability of every method per segment at each measured scale (the factor-2 runs)."""
    rows = []
    for s, t in sorted(tables.items()):
        for name, key in segs:
            tab = t[key] if isinstance(t, dict) else t
            for r in tab.itertuples(index=False):
                rows.append(
                    {
                        label: fmt(s, 3),
                        "segment": name,
                        "method": r.key,
                        "J_s": fmt(r.J_s),
                        "stability": r.stability,
                        "max ‖v_d − B u‖∞": fmt(r.max_v_discrepancy),
                    }
                )
    return markdown_table(pd.DataFrame(rows))


def margin_figures(frames: list, scenarios, figdir: Path, rel) -> list[str]:
    """Draw the margin figures (one per scan) of margin result ``frames`` (titles from their job tables).

    Method labels come from the report's ``scenarios`` (the scenario methods' keys are distinct).
    """
    from doa.margin.figures import write_margin_figures

    names = {m.key: m.label for sc in scenarios for m in sc.methods}
    L = []
    for part in frames:
        cfg = part.attrs.get("config", {})
        scans = cfg.get("scan", [])
        titles = {s["name"]: s.get("title", s["name"]) for s in scans}
        labels = {s["name"]: names for s in scans if "scenario" in s}
        for p in write_margin_figures(part, figdir, cfg.get("name", "margins"), titles, labels):
            L += [f"![{p.stem}]({rel(p)})", ""]
    return L


def example1_section(ev, extras: dict, figdir: Path, rel) -> list[str]:
    """Write Example 1: Tables 1-3 with their margins, the factor-2 runs, the margin figures, Figs. 2-4."""
    from doa.simulation.scenario_figures import scenario_figures

    sc1, sc4 = extras["scenarios"][0], extras["scenarios"][3]
    tabs1, tabs4 = extras["tables"][0], extras["tables"][3]
    mg = Margins(ev.margins)
    L = [
        "## Example 1: ADMIRE (§4.1)",
        "",
        f"Scenario `{sc1.name}` (`jobs/example1-admire.toml`): x0 = "
        f"{np.round(np.rad2deg(sc1.x0), 3).tolist()} (deg, deg/s), Ts = {sc1.plant.Ts} s, {sc1.steps} "
        "samples; "
        "events " + ", ".join(_event_text(e, sc1.plant.Ts) for e in sc1.events) + ".",
        "J_s is eq. 28 (sum read for the printed product) over the condition's 25 s, angles in radians; the "
        "paper does not give its units or x0, so only ratios between methods and conditions compare.  "
        "Computation time: the controller's step (MPC + allocation), median and 95th percentile over the "
        "segment, on this machine; the paper's times are Matlab/YALMIP seconds per step.  *Margin*: the "
        "range "
        "of the scalar over which the method's segment stays stable, from "
        "`jobs/margin-example1-scenario.toml` "
        "(scenario, simulated and classified) and `jobs/report-margin-example1.toml` (fixed fault, certified "
        "by the estimator; the x0 scale is r_lo / |x0| along x0).",
        "",
    ]
    titles = {
        "1": "Table 1: fault-free actuators",
        "2": "Table 2: tighter range",
        "3": "Table 3: stuck actuator",
    }
    for k in ("1", "2", "3"):
        L += [f"### {titles[k]}", "", _table_md(tabs1[k], mg, k)]
    L += [
        "Stability: `stable` when the largest output error over the last 10% of the segment is ≤ 5% of its "
        "peak, `unstable` when the run diverged (|x|∞ > 1e6) or that error is > 50% of the peak, `bounded` "
        "otherwise.",
        "",
        f"Sensitivity (not in the paper): Table 3 again with the right elevon stuck at −5° from t = 50 s "
        f"(`{sc4.name}`) instead of at its position at that time:",
        "",
        _table_md(tabs4["3"]),
        "The factor-2 neighbours of the point (x0 ×½ and ×2, every other setting as above), from which the "
        "cost claims' margins are read:",
        "",
        _scales_table(ev.ex1, (("fault-free", "1"), ("tighter", "2"), ("stuck", "3")), "x0 ×"),
        "### Margins of Example 1",
        "",
    ]
    L += margin_figures(extras["margins"][1::-1], extras["scenarios"], figdir, rel)
    figs = scenario_figures(extras["records"][sc1.name], sc1, figdir)
    return L + _fig_section(sc1, figs, rel)


def example2_section(ev, extras: dict, figdir: Path, rel) -> list[str]:
    """Write Example 2: the table, the slow reference, the factor-2 runs, the margin figures, Figs. 6-9."""
    from doa.simulation.scenario_figures import scenario_figures

    sc2, sc3 = extras["scenarios"][1], extras["scenarios"][2]
    L = [
        "## Example 2: planar robot (§4.2)",
        "",
        f"Scenario `{sc2.name}` (`jobs/example2-robot.toml`): reference {sc2.reference}, start at rest at "
        "the "
        f"centre, {sc2.duration_s:g} s, rate limits clipped (eq. 9).  J_s over the whole run with the "
        "tracking "
        "error.",
        "",
        _table_md(extras["tables"][1]["E2"]),
        f"Sensitivity (not in the paper): the same runs with a circle of period "
        f"{sc3.reference.get('period_s')} s (`{sc3.name}`):",
        "",
        _table_md(extras["slow"]),
        "The factor-2 neighbours of the reference period:",
        "",
        _scales_table(ev.ex2, (("whole run", None),), "period (s)"),
        "### Margins of Example 2 (`jobs/margin-example2.toml`)",
        "",
    ]
    L += margin_figures(extras["margins"][2:], extras["scenarios"], figdir, rel)
    figs = scenario_figures(extras["records"][sc2.name], sc2, figdir)
    return L + _fig_section(sc2, figs, rel)


def _event_text(e, Ts: float) -> str:
    fault = f"({e.fault})" if e.fault else ""
    actuator = f"(u{e.actuator + 1})" if e.actuator is not None else ""
    return f"{e.kind}{fault}{actuator} at {e.t * Ts:g} s"


def _fig_section(sc, figs, rel) -> list[str]:
    lines = []
    for mt in sc.methods:
        if mt.figure is None:
            continue
        p = next((f for f in figs if f.name == f"fig{mt.figure}-{mt.key}.png"), None)
        if p is None:
            continue
        events = " (then the scenario's events)" if sc.events else ""
        lines += [
            f"**Fig. {mt.figure}** — {mt.label}, starting from fault `{mt.fault}`{events}.  "
            f"Paper: {PAPER_FIGURES.get(mt.figure, '')}",
            "",
            f"![Fig. {mt.figure}]({rel(p)})",
            "",
        ]
    for p in figs:
        what = {
            "overlay": "the methods overlaid, one panel per output (the transients the paper compares)",
            "workspace": "the end-effector path in the workspace frame; a run that leaves it is marked "
            "failed",
        }.get(p.name.split("-")[0])
        if what:
            lines += [f"**{p.stem}** — {what}.", "", f"![{p.stem}]({rel(p)})", ""]
    if sc.region:
        no = str(sc.region.get("figure", "9"))
        p = next((f for f in figs if f.name == f"fig{no}-regions.png"), None)
        if p is not None:
            lines += [
                f"**Fig. {no}** — dynamic feasible regions (eq. 25) of `{sc.region['method']}` at "
                f"samples {sc.region['from_sample']}-{sc.region['to_sample']}, dots: the chosen v_d.  "
                f"Paper: {PAPER_FIGURES.get(no, '')}",
                "",
                f"![Fig. {no}]({rel(p)})",
                "",
            ]
    return lines


__all__ = ["assumptions_table", "example1_section", "example2_section", "table_margins", "volume_ratios"]
