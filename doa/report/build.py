"""``doa report``: ``reports/REPORT.md`` from stored results, every claim of the paper with its margin.

Reads the scenario records (Examples 1 and 2), the Figs. 10-12 estimates (slice, projection, matched weight),
the sweeps and the margin results from ``results/``, running the job files whose results are missing, and runs
the factor-2 neighbours of the scenarios (x0 ×½ and ×2, reference period ×½ and ×2) and the dense-scan
validation (:mod:`doa.estimator.validation`) at report time.  It writes the figures to ``reports/figures/``
and the report with its claims table (:mod:`doa.report.claims`), tables and sections
(:mod:`doa.report.sections`).

Example 1's margins come from ``jobs/report-margin-example1.toml``, a lighter copy of
``jobs/margin-example1.toml`` (8 directions instead of 16, six conditions, a 1 % bracket) so that the whole
report regenerates from scratch on two cores in under 10 minutes; the other margin jobs are the committed
ones.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Callable

import pandas as pd

from doa.core.atomic import write_text
from doa.report.claims import Evidence
from doa.report.claims_table import claims, summary
from doa.report.knowledge import KNOWLEDGE_JOBS, knowledge_section
from doa.report.robustness import ROBUSTNESS_JOBS, robustness_section
from doa.report.sections import assumptions_table, volume_ratios

__all__ = ["assumptions_table", "build_report", "claims", "ensure_results", "gather", "volume_ratios"]

REPO = Path(__file__).resolve().parents[2]
SCENARIO_JOBS = (
    "jobs/example1-admire.toml",
    "jobs/example2-robot.toml",
    "jobs/example2-robot-slow.toml",
    "jobs/example1-admire-stuck5.toml",
)
DOA_JOB = "jobs/figs10-12.toml"
# Figs. 10-12 as the paper made them, and the matched-weight FCA-MPC (controller "fca-lq" in the report)
FIG_JOBS = {
    "projection": "jobs/figs10-12-projection.toml",
    "slice-matched": "jobs/figs10-12-slice-matched.toml",
    "projection-matched": "jobs/figs10-12-projection-matched.toml",
}
SWEEP_JOBS = ("jobs/horizon-sweep.toml", "jobs/stuck-sweep.toml")  # beyond the paper (about 2 min in all)
MARGIN_JOBS = (
    "jobs/report-margin-example1.toml",
    "jobs/margin-example1-scenario.toml",
    "jobs/margin-example2.toml",
)
FACTORS = (0.5, 2.0)  # the factor-2 neighbours of each scenario's point


def _scenario_todo(jobs: int) -> list:
    from doa.core.jobfiles import find_job, read_job
    from doa.simulation.scenarios import parse_scenario, run_scenario, write_scenario

    todo = []
    for job in SCENARIO_JOBS:
        sc = parse_scenario(*read_job(find_job(job))[1:])
        todo.append((sc.name, job, Path(sc.out), lambda sc=sc: write_scenario(run_scenario(sc), sc)))
    for job, sc in (
        (SCENARIO_JOBS[0], parse_scenario(*read_job(find_job(SCENARIO_JOBS[0]))[1:])),
        (SCENARIO_JOBS[1], parse_scenario(*read_job(find_job(SCENARIO_JOBS[1]))[1:])),
    ):
        for f in FACTORS:
            var = scaled_scenario(sc, f)
            todo.append(
                (
                    var.name,
                    f"{job} ×{f:g}",
                    Path(var.out),
                    lambda var=var: write_scenario(run_scenario(var), var),
                )
            )
    return todo


def scaled_scenario(sc, factor: float):
    """Return the scenario with its scalar times ``factor`` (x0 of a regulation, period of a tracking)."""
    if sc.reference.get("kind", "zero") == "zero":
        what, changes = "x0", {"x0": factor * sc.x0}
    else:
        what = "period"
        changes = {"reference": {**sc.reference, "period_s": factor * float(sc.reference["period_s"])}}
    name = f"{sc.name}-{what}-x{factor:g}"
    out = str(Path(sc.out).with_name(f"{name}.parquet"))
    return dataclasses.replace(
        sc, name=name, out=out, raw={**sc.raw, "name": name, f"{what}_factor": factor}, **changes
    )


def ensure_results(jobs: int = 2, on_event: Callable[[str, dict], None] | None = None) -> dict[str, Path]:
    """Run the scenario, Figs. 10-12, sweep and margin jobs whose results files are missing; return the paths.

    Every job file is read and validated first; ``on_event("job", {"job": ..., "out": ...})`` is called
    before each job that has to run.
    """
    from doa.core.jobfiles import find_job, read_job
    from doa.estimator.batch import estimate
    from doa.estimator.jobs import estimate_config, estimate_options
    from doa.estimator.projection import project_estimate
    from doa.margin.job import parse_margin_job, run_margins
    from doa.results.schema import read_results
    from doa.results.support import projection_path
    from doa.sweep.sweeps import run_sweep, sweep_from_table

    todo = _scenario_todo(jobs)
    for key, job in {"figs10-12": DOA_JOB, **FIG_JOBS}.items():
        cfg, _ = estimate_config(*read_job(find_job(job))[1:], jobs=jobs)
        todo.append((key, job, Path(cfg.out), lambda cfg=cfg: estimate(cfg)))
        opts = estimate_options(*read_job(find_job(job))[1:])
        if opts["projection"]:  # the true projection's support search, beside the results (when missing)
            todo.append((f"{key}.support", f"{job} (projection)", projection_path(cfg.out),
                         lambda cfg=cfg, o=opts: project_estimate(cfg, read_results(cfg.out), o["projection"],
                                                                  o["projection_evals"], path=cfg.out)))
    for job in (*SWEEP_JOBS, *KNOWLEDGE_JOBS.values(), *ROBUSTNESS_JOBS.values()):
        sweep, _ = sweep_from_table(*read_job(find_job(job))[1:], jobs=jobs)
        todo.append((Path(job).stem, job, Path(sweep.base.out), lambda sweep=sweep: run_sweep(sweep)))
    for job in MARGIN_JOBS:
        mj = dataclasses.replace(parse_margin_job(*read_job(find_job(job))[1:]), jobs=jobs)
        todo.append((Path(job).stem, job, Path(mj.out), lambda mj=mj: run_margins(mj)))
    paths = {}
    for key, job, out, compute in todo:
        if not out.is_file() or (key.endswith(".support") and _stale(out)):
            if on_event:
                on_event("job", {"job": job, "out": str(out)})
            compute()
        paths[key] = out
    return paths


def _stale(support: Path) -> bool:
    """Whether a support-search table was written for another run of its estimate (then recomputed)."""
    from doa.results.schema import read_metadata
    from doa.results.support import read_projection

    results = support.with_name(support.name.replace(".projection.parquet", ".parquet"))
    return read_projection(results, read_metadata(results).get("config_hash")) is None


def _with_matched(base: Path, matched: Path | None) -> pd.DataFrame:
    """Return an estimate with the matched-weight FCA-MPC rows added as controller ``fca-lq``."""
    from doa.results.schema import read_results

    df = read_results(base)
    if matched is None or not Path(matched).is_file():
        return df
    lq = read_results(matched)
    lq = lq[lq.controller == "fca"].assign(controller="fca-lq")
    out = pd.concat([df, lq], ignore_index=True)
    out.attrs = df.attrs
    return out


def _support(paths: dict) -> pd.DataFrame | None:
    """Return the support-search tables of the projection estimates (the matched one's rows as ``fca-lq``)."""
    from doa.results.schema import read_metadata
    from doa.results.support import read_projection

    parts = []
    for key, rename in (("projection", None), ("projection-matched", "fca-lq")):
        if f"{key}.support" not in paths:
            continue
        t = read_projection(paths[key], read_metadata(paths[key]).get("config_hash"))
        if t is not None:
            parts.append(t[t.controller == "fca"].assign(controller=rename) if rename else t)
    if not parts:
        return None
    out = pd.concat(parts, ignore_index=True)
    out.attrs = parts[0].attrs
    return out


def gather(paths: dict, jobs: int = 2) -> tuple[Evidence, dict]:
    """Read every result the report uses; return the claims' :class:`Evidence` and the sections' extras."""
    from doa.core.jobfiles import find_job
    from doa.margin.job import read_margins
    from doa.results.metrics import summarize
    from doa.simulation.scenario_figures import region_polygons
    from doa.simulation.scenarios import read_records, read_scenario, scenario_tables
    from doa.sweep.sweeps import read_sweep

    scs = [read_scenario(find_job(j)) for j in SCENARIO_JOBS]
    recs = {sc.name: read_records(paths[sc.name]) for sc in scs}
    tabs = [scenario_tables(recs[sc.name], sc) for sc in scs]
    ex1 = {1.0: tabs[0]}
    ex2 = {float(scs[1].reference["period_s"]): tabs[1]["E2"]}
    for f in FACTORS:
        v1, v2 = scaled_scenario(scs[0], f), scaled_scenario(scs[1], f)
        ex1[f] = scenario_tables(read_records(paths[v1.name]), v1)
        ex2[float(v2.reference["period_s"])] = scenario_tables(read_records(paths[v2.name]), v2)["E2"]
    frames = [read_margins(paths[Path(j).stem]) for j in MARGIN_JOBS]  # Example 1 (two), Example 2
    margins = pd.concat(frames, ignore_index=True)
    sweeps = {}
    for job in SWEEP_JOBS:
        key = Path(job).stem
        if key in paths:
            df = read_sweep(paths[key])
            sweeps[key] = summarize(df, df.attrs.get("infeasible"))
    slice_ = _with_matched(paths["figs10-12"], paths.get("slice-matched"))
    proj = (
        _with_matched(paths["projection"], paths.get("projection-matched")) if "projection" in paths else None
    )
    regions = []
    if scs[1].region:
        r = scs[1].region
        regions = region_polygons(
            recs[scs[1].name], scs[1], r["method"], range(int(r["from_sample"]), int(r["to_sample"]) + 1)
        )
    ev = Evidence(
        ex1=ex1,
        ex2=ex2,
        margins=margins,
        stuck5=tabs[3]["3"],
        slice=slice_,
        projection=proj,
        support=_support(paths),
        sweeps=sweeps,
        volumes=volume_ratios(),
        regions=regions,
        point_period=float(scs[1].reference["period_s"]),
    )
    extras = {"margins": frames, "scenarios": scs, "records": recs, "tables": tabs, "slow": tabs[2]["E2"]}
    return ev, extras


def claims_section(rows) -> list[str]:
    """Return the claims table (every claim of the paper with its verdict, margin and fragility)."""
    L = [
        "## Claims of the paper",
        "",
        "Every claim of the abstract, §1, §3.3, §4 and §5.  *Verdict*: at the paper's point (the report's "
        "runs below).  *Margin*: the parameter range over which that verdict holds, from the margin results "
        "(thresholds bisected per method) or from the runs at the factor-2 neighbours of the point (x0 ×½, "
        "×2; "
        "reference period ×½, ×2) and the sweeps.  **fragile**: the verdict flips within a factor 2 of the "
        "chosen point; `–`: the claim has no scalar to vary (it holds by construction).",
        "",
        "| # | where | claim | verdict at the point | measured | margin (where the verdict holds) | fragile "
        "| note |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for i, c in enumerate(rows):
        frag = "–" if c.fragile is None else ("**fragile**" if c.fragile else "no")
        L.append(
            f"| C{i + 1} | {c.where} | {c.claim} | **{c.verdict}** | {c.measured} | {c.margin} | {frag} | "
            f"{c.note} |"
        )
    return L + [""]


def build_report(
    out: str | Path = "reports/REPORT.md",
    figures: str | Path | None = None,
    jobs: int = 2,
    on_event: Callable[[str, dict], None] | None = None,
) -> Path:
    """Write the report (running missing results first, announced through ``on_event``); returns its path.

    The report is the one writer of its folder (``reports/``): the figures go to ``figures`` (default
    ``reports/figures/``), every file through the atomic writer.
    """
    from doa.report import domain as rd
    from doa.report import sections as rs

    out = Path(out)
    figdir = Path(figures) if figures else out.parent / "figures"
    paths = ensure_results(jobs=jobs, on_event=on_event)
    ev, extras = gather(paths, jobs)

    def rel(p):
        p = Path(p)
        return p.relative_to(out.parent).as_posix() if p.is_relative_to(out.parent) else str(p)

    rows = claims(ev)
    L = [
        "# Reproduction report: FCA-MPC (Examples 1-3)",
        "",
        "Generated by `doa report` from the stored results under `results/` (missing ones are computed first "
        "from the job files named in each section).  Every number below is computed from those files; the "
        "paper's values are quoted from its Tables 1-3 and text.  The paper's figures are not available as "
        "images: each of ours is shown beside what the paper says it shows.",
        "",
        "**Summary.** " + summary(rows),
        "",
    ]
    L += claims_section(rows)
    L += rs.example1_section(ev, extras, figdir, rel)
    L += rs.example2_section(ev, extras, figdir, rel)
    L += rd.example3_section(ev, figdir, rel)
    L += rd.validation_section(jobs)
    L += rd.sweep_section(paths, figdir, rel)
    L += knowledge_section(paths, figdir, rel)
    L += robustness_section(paths, figdir, rel)
    L += rd.closing_sections()
    return write_text(out, "\n".join(L) + "\n")
