"""``doa report``: ``reports/REPORT.md`` from stored results, ours beside the paper's.

Reads the scenario records (Examples 1 and 2) and the Figs. 10-12 estimate from ``results/``, running the
job files whose results are missing, writes the figures to ``reports/figures/`` and the report with its
tables, the assumptions table of the README and a claims table computed from the measurements.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd

from .atomic import save_figure, write_text
from .claims import claims, fmt
from .metrics import summarize
from .tables import markdown_table

REPO = Path(__file__).resolve().parent.parent
SCENARIO_JOBS = ("jobs/example1-admire.toml", "jobs/example2-robot.toml", "jobs/example2-robot-slow.toml",
                 "jobs/example1-admire-stuck5.toml")
DOA_JOB = "jobs/figs10-12.toml"
SWEEP_JOBS = ("jobs/horizon-sweep.toml", "jobs/stuck-sweep.toml")  # beyond the paper (about 2 min in all)

# what the paper says each figure shows (the paper's figures are not available as images)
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


def ensure_results(jobs: int = 2, on_event: Callable[[str, dict], None] | None = None) -> dict[str, Path]:
    """Run the scenario, Figs. 10-12 and sweep jobs whose results files are missing; return their paths.

    Every job file is read and validated first; ``on_event("job", {"job": ..., "out": ...})`` is called
    before each job that has to run.
    """
    from .batch import estimate
    from .jobs import estimate_config, read_job
    from .scenarios import parse_scenario, run_scenario, write_scenario
    from .sweeps import run_sweep, sweep_from_table

    todo = []  # (key, job file, results path, how to compute it)
    for job in SCENARIO_JOBS:
        sc = parse_scenario(*read_job(REPO / job)[1:])
        todo.append((sc.name, job, Path(sc.out), lambda sc=sc: write_scenario(run_scenario(sc), sc)))
    cfg, _ = estimate_config(*read_job(REPO / DOA_JOB)[1:], jobs=jobs)
    todo.append(("figs10-12", DOA_JOB, Path(cfg.out), lambda: estimate(cfg)))
    for job in SWEEP_JOBS:
        sweep, _ = sweep_from_table(*read_job(REPO / job)[1:], jobs=jobs)
        todo.append((Path(job).stem, job, Path(sweep.base.out), lambda sweep=sweep: run_sweep(sweep)))
    paths = {}
    for key, job, out, compute in todo:
        if not out.is_file():
            if on_event:
                on_event("job", {"job": job, "out": str(out)})
            compute()
        paths[key] = out
    return paths


def sweep_section(paths: dict, figdir: Path, rel) -> list[str]:
    """Beyond the paper: FCA-MPC versus standard MPC across horizons and stuck positions."""
    from .sweep_figures import write_sweep_figures
    from .sweeps import read_sweep

    L = ["## Beyond the paper: horizon and stuck-position sweeps", "",
         "The paper compares the controllers at one setting.  `jobs/horizon-sweep.toml` repeats Figs. 10-12 "
         "for N ∈ {3, 5, 8, 10, 15, 20} (grid:32); `jobs/stuck-sweep.toml` sticks actuator 2 at −1 … 1 "
         "(step 0.25) with 64 quasi-uniform rays over the whole 14-D state space.  FCA wins: rays where "
         "FCA-MPC's r_lo exceeds standard MPC's by more than the tolerance (rays whose search ended not "
         "star-shaped are left out).", ""]
    for key, cols in (("horizon-sweep", ["N", "fault", "area_fca_over_standard", "frac_fca_gt_standard",
                                         "frac_certified", "mean_r_over_ncr"]),
                      ("stuck-sweep", ["stuck_position", "fca_over_standard", "fca_over_standard_lo",
                                       "fca_over_standard_hi", "frac_fca_gt_standard", "frac_certified",
                                       "mean_r_over_ncr"])):
        if key not in paths:
            continue
        df = read_sweep(paths[key])
        table = summarize(df, df.attrs.get("infeasible"))
        fca = table[table.controller == "fca"][[c for c in cols if c in table.columns]]
        L += [f"**{key}** (`{paths[key]}`; FCA rows; ratios FCA / standard):", "", markdown_table(fca)]
        wins = fca.frac_fca_gt_standard.astype(float)
        measured = (f"FCA-MPC's r_lo exceeds standard MPC's on at most {100 * wins.max():.3g} % of the rays "
                    f"at any point (mean {100 * wins.mean():.3g} %)")
        if "area_fca_over_standard" in fca:
            a = fca.area_fca_over_standard.astype(float)
            measured += f"; projected-area ratio FCA / standard {a.min():.3g} to {a.max():.3g}"
        L += [f"Measured: {measured}.", ""]
        for p in write_sweep_figures(df, figdir):
            if p.suffix == ".png":
                L += [f"![{key}]({rel(p)})", ""]
    L += ["In 14 dimensions mean(r¹⁴) is dominated by the largest radius among 64 rays, so the volume ratios "
          "and their bootstrap intervals are wide; the per-ray win fractions are the robust comparison.", ""]
    return L


def assumptions_table(readme: Path = REPO / "README.md") -> str:
    """Return the README's "Assumptions" table, verbatim."""
    lines = readme.read_text().splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith("## Assumptions"))
    rows = []
    for ln in lines[start + 1:]:
        if ln.startswith("## "):
            break
        if ln.startswith("|"):
            rows.append(ln)
    return "\n".join(rows) + "\n"


def volume_ratios() -> pd.DataFrame:
    """Compute vol(feasible region) / vol(attainable set) per plant and fault at the nominal B.

    QCAT's ``vview`` figure: the static pseudo-inverse allocator with the plant's W_p.
    """
    from .allocation import build_allocator
    from .errors import DoaError
    from .plant import load_plant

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
            recs.append({"plant": name, "fault": fault.name, "d": plant.d, "m": plant.m,
                         "W_p": "plant's (I)", "ratio": ratio, "note": note or fault.description})
    return pd.DataFrame(recs)


def _table_md(tab: pd.DataFrame) -> str:
    out = tab.copy()
    out["J_s (ours)"] = [fmt(j) if not math.isnan(j) else (f"{fmt(jp)} (run stopped)" if not math.isnan(jp)
                                                           else "–")
                         for j, jp in zip(out.J_s, out.J_s_partial, strict=True)]
    out["paper J_s"] = [fmt(v) for v in out.paper_J_s]
    out["paper time (µs)"] = [fmt(v * 1e6 if isinstance(v, float) else v) for v in out.paper_time_s]
    out = out[["method", "J_s (ours)", "paper J_s", "stability", "max_v_discrepancy", "median_us", "p95_us",
               "paper time (µs)"]]
    out = out.rename(columns={"max_v_discrepancy": "max ‖v_d − B u‖∞", "median_us": "time median (µs)",
                              "p95_us": "time p95 (µs)"})
    return markdown_table(out)


def build_report(out: str | Path = REPO / "reports" / "REPORT.md", figures: str | Path | None = None,
                 jobs: int = 2, on_event: Callable[[str, dict], None] | None = None) -> Path:
    """Write the report (running missing results first, announced through ``on_event``); returns its path.

    The report is the one writer of its folder (``reports/``): the figures go to ``figures`` (default
    ``reports/figures/``), every file through the atomic writer.
    """
    from .results import read_results
    from .scenario_figures import scenario_figures
    from .scenarios import read_records, read_scenario, scenario_tables

    out = Path(out)
    figdir = Path(figures) if figures else out.parent / "figures"
    paths = ensure_results(jobs=jobs, on_event=on_event)
    scs = [read_scenario(REPO / j) for j in SCENARIO_JOBS]
    tabs = [scenario_tables(read_records(paths[sc.name]), sc) for sc in scs]
    figs = [p for sc in scs[:2] for p in scenario_figures(read_records(paths[sc.name]), sc, figdir)]
    est = read_results(paths["figs10-12"])
    doa_sum = summarize(est)

    def rel(p):
        p = Path(p)
        return p.relative_to(out.parent).as_posix() if p.is_relative_to(out.parent) else str(p)

    L = ["# Reproduction report: FCA-MPC (Examples 1-3)", "",
         "Generated by `doa report` from the stored results under `results/` (missing ones are computed "
         "first from `jobs/example1-admire.toml`, `jobs/example1-admire-stuck5.toml`, "
         "`jobs/example2-robot.toml`, `jobs/example2-robot-slow.toml` and `jobs/figs10-12.toml`).  Every "
         "number below is computed from those files; the paper's values are quoted from its Tables 1-3 and "
         "text.  The paper's figures are not available as images: each of ours is shown beside what the "
         "paper says it shows.", ""]
    L += ["## Claims of the paper's §4", "", "| where | claim | reproduced | measured | note |",
          "|---|---|---|---|---|"]
    for c in claims(tabs[0], tabs[1]["E2"], tabs[2]["E2"], doa_sum, tabs[3]["3"], est):
        L.append(f"| {c.where} | {c.claim} | **{c.reproduced}** | {c.measured} | {c.note} |")
    L += _example1_section(scs[0], scs[3], tabs[0], tabs[3], figs, rel)
    L += _example2_section(scs[1], scs[2], tabs[1], tabs[2], figs, rel)
    L += _example3_section(est, doa_sum, figdir, rel)
    L += sweep_section(paths, figdir, rel)
    L += ["## Feasible region versus attainable set", "",
          "vol(P)/vol(AMS) of the static pseudo-inverse allocator (QCAT's `vview` figure) at the nominal B "
          "and the plant's W_p; P ⊆ AMS always, so the ratio is ≤ 1.", "", markdown_table(volume_ratios())]
    L += ["## Assumptions (values the paper does not give)", "", "From the README:", "", assumptions_table()]
    return write_text(out, "\n".join(L) + "\n")


def _event_text(e, Ts: float) -> str:
    fault = f"({e.fault})" if e.fault else ""
    actuator = f"(u{e.actuator + 1})" if e.actuator is not None else ""
    return f"{e.kind}{fault}{actuator} at {e.t * Ts:g} s"


def _example1_section(sc1, sc4, tabs1: dict, tabs4: dict, figs, rel) -> list[str]:
    L = ["", "## Example 1: ADMIRE (§4.1)", "",
         f"Scenario `{sc1.name}`: x0 = {np.round(np.rad2deg(sc1.x0), 3).tolist()} (deg, deg/s), Ts = "
         f"{sc1.plant.Ts} s, {sc1.steps} samples; events "
         + ", ".join(_event_text(e, sc1.plant.Ts) for e in sc1.events) + ".",
         "J_s is eq. 28 (sum read for the printed product) over the condition's 25 s, angles in radians; "
         "the paper does not give its units or x0, so only ratios between methods and conditions compare.  "
         "Computation time: the controller's step (MPC + allocation), median and 95th percentile over the "
         "segment, on this machine; the paper's times are Matlab/YALMIP seconds per step.", ""]
    titles = {"1": "Table 1: fault-free actuators", "2": "Table 2: tighter range",
              "3": "Table 3: stuck actuator"}
    for k in ("1", "2", "3"):
        L += [f"### {titles[k]}", "", _table_md(tabs1[k])]
    L += ["Stability: `stable` when the largest output error over the last 10% of the segment is ≤ 5% of its "
          "peak, `unstable` when the run diverged (|x|∞ > 1e6) or that error is > 50% of the peak, `bounded` "
          "otherwise.", ""]
    L += [f"Sensitivity (not in the paper): Table 3 again with the right elevon stuck at −5° from t = 50 s "
          f"(`{sc4.name}`) instead of at its position at that time:", "", _table_md(tabs4["3"])]
    return L + _fig_section(sc1, figs, rel)


def _example2_section(sc2, sc3, tabs2: dict, tabs3: dict, figs, rel) -> list[str]:
    L = ["## Example 2: planar robot (§4.2)", "",
         f"Scenario `{sc2.name}`: reference {sc2.reference}, start at rest at the centre, "
         f"{sc2.duration_s:g} s, rate limits clipped (eq. 9).  J_s over the whole run with the tracking "
         "error.", "",
         _table_md(tabs2["E2"]),
         f"Sensitivity (not in the paper): the same runs with a circle of period "
         f"{sc3.reference.get('period_s')} s (`{sc3.name}`):", "", _table_md(tabs3["E2"])]
    return L + _fig_section(sc2, figs, rel)


def _example3_section(est: pd.DataFrame, doa_sum: pd.DataFrame, figdir: Path, rel) -> list[str]:
    from .figures import plot_doa, pyplot

    L = ["## Example 3: domains of attraction (§4.3, Figs. 10-12)", "",
         "From `results/figs10-12.parquet` (`doa run jobs/figs10-12.toml`): mimo2x5, 64 grid rays in the "
         "(y1, y2) plane per fault and controller.  The paper: the domain of the proposed method is "
         "'significantly larger' than standard MPC's, and faults reduce it.", "",
         markdown_table(doa_sum[["fault", "controller", "rays", "ok", "capped", "other", "area",
                                 "area_lower_bound", "area_common", "area_fca_over_standard",
                                 "mean_r_over_ncr"]])]
    pngs = {}
    for fault in est.fault.unique():  # PNG only (the SVGs of `doa plot` are not committed)
        fig = plot_doa(est, fault)
        pngs[fault] = save_figure(fig, figdir / f"doa-{est.plant.iloc[0]}-{fault}.png", dpi=110,
                                  bbox_inches="tight")
        pyplot().close(fig)
    for fig_no, fault in (("10", "none"), ("11", "tighter"), ("12", "stuck")):
        if fault in pngs:
            L += [f"**Fig. {fig_no}** (fault `{fault}`). Paper: FCA-MPC's domain larger than standard MPC's.",
                  "", f"![Fig. {fig_no}]({rel(pngs[fault])})", ""]
    return L


def _fig_section(sc, figs, rel) -> list[str]:
    lines = []
    for mt in sc.methods:
        if mt.figure is None:
            continue
        p = next((f for f in figs if f.name == f"fig{mt.figure}-{mt.key}.png"), None)
        if p is None:
            continue
        events = " (then the scenario's events)" if sc.events else ""
        lines += [f"**Fig. {mt.figure}** — {mt.label}, starting from fault `{mt.fault}`{events}.  "
                  f"Paper: {PAPER_FIGURES.get(mt.figure, '')}", "", f"![Fig. {mt.figure}]({rel(p)})", ""]
    if sc.region:
        no = str(sc.region.get("figure", "9"))
        p = next((f for f in figs if f.name == f"fig{no}-regions.png"), None)
        if p is not None:
            lines += [f"**Fig. {no}** — dynamic feasible regions (eq. 25) of `{sc.region['method']}` at "
                      f"samples {sc.region['from_sample']}-{sc.region['to_sample']}, dots: the chosen v_d.  "
                      f"Paper: {PAPER_FIGURES.get(no, '')}", "", f"![Fig. {no}]({rel(p)})", ""]
    return lines
