"""Margins: each claim's scalar bisected per method, so a verdict comes with the range over which it holds.

:func:`run_margins` runs every scan of a ``[margin]`` job (:mod:`doa.margin.spec`) and writes one Parquet
file (:mod:`doa.margin.table`).  A fixed fault is decided by the estimator's certificates (the x0 scale is a
domain of attraction along one ray, :mod:`doa.margin.estimate`; a fault parameter at a fixed x0 by certified
runs), a scenario by simulation and segment classification; the probes, the bisection and the choices the
issue leaves open are documented in :mod:`doa.margin.probes`.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import pandas as pd
from joblib import Parallel, delayed

from doa.core.errors import JobError, MarginError
from doa.core.jobfiles import JOB_KINDS
from doa.margin.estimate import x0_rows
from doa.margin.probes import CertifiedProbe, Flip, ScenarioProbe, bisect_row, factor2, find_flip
from doa.margin.spec import SCALARS, MarginJob, parse_margin_job, read_margin_job
from doa.margin.table import MARGIN_SCHEMA, read_margins

__all__ = ["CertifiedProbe", "Flip", "MARGIN_SCHEMA", "MarginError", "MarginJob", "SCALARS", "ScenarioProbe",
           "bisect_row", "factor2", "find_flip", "parse_margin_job", "read_margin_job", "read_margins",
           "margin_job", "margin_tables", "run_margins"]

TABLE_COLUMNS = ["margin", "condition", "method", "seek", "decided_by", "threshold", "lo", "hi", "point",
                 "verdict_point", "verdict_fail", "fragile", "status"]


@dataclass
class MarginOutcome:
    """What a ``[margin]`` job did: its rows, the tables to show, the files written, its wall time."""

    rows: pd.DataFrame
    tables: dict[str, pd.DataFrame]
    path: Path
    figures: list[Path] = field(default_factory=list)
    wall_s: float = 0.0


def margin_tables(df: pd.DataFrame) -> dict[str, pd.DataFrame]:
    """Tabulate the rows along x0 (or of a scenario) and the other directions' min and median."""
    main = df[df.direction.isna() | (df.direction == "x0")][TABLE_COLUMNS]
    tables = {"margins": main.astype(object).where(main.notna(), "–")}
    extra = df[df.direction.notna() & (df.direction != "x0")]
    if len(extra):
        tables["other directions (scale relative to |x0|)"] = (
            extra.groupby(["margin", "condition", "method"], sort=False)
            .agg(directions=("threshold", "size"), min_threshold=("threshold", "min"),
                 median_threshold=("threshold", "median"),
                 not_ok=("status", lambda s: int((s != "ok").sum())), fragile=("fragile", "sum"))
            .reset_index())
    return tables


def margin_job(table: dict, path: Path, jobs: int | None = None, out: str | None = None,
               on_event: Callable[[str, dict], None] | None = None, **unsupported) -> MarginOutcome:
    """Run every scan of a ``[margin]`` job (``doa run``, ``doa margin``); write its Parquet and figures.

    The output is claimed first (:func:`doa.core.outputs.claim`: one writer, no device, FIFO or foreign
    file without ``force``).  SIGTERM and SIGINT stop the workers (they also exit on their own when this
    process dies, :func:`doa.estimator.pool.watch_parent`) and end with one line, nothing written.
    """
    from doa.core.outputs import claim
    from doa.margin.figures import write_margin_figures

    force = bool(unsupported.pop("force", False))
    if unsupported:
        raise JobError(f"{path}: {', '.join('--' + k for k in sorted(unsupported))} does not apply to margin "
                       "jobs (they run on the local process pool)")
    job = parse_margin_job(table, Path(path))
    if jobs is not None:
        job = dataclasses.replace(job, jobs=jobs)
    if out is not None:
        job = dataclasses.replace(job, out=str(out))
    progress = None
    if on_event is not None:
        def progress(done: int, total: int, label: str) -> None:
            on_event("margin", {"done": done, "total": total, "label": label})
    t0 = time.perf_counter()
    with claim(job.out, "margin", force) as target:
        job = dataclasses.replace(job, out=str(target))
        df = _interruptible(job, progress)
    res = Path(df.attrs["path"])
    figs = Path(job.figures) if job.figures else res.parent
    labels = {s.name: {m.key: m.label for m in s.scenario.methods}
              for s in job.scans if s.scenario is not None}
    written = write_margin_figures(df, figs, res.stem, {s.name: s.title for s in job.scans}, labels)
    return MarginOutcome(df, margin_tables(df), res, list(written), time.perf_counter() - t0)


def _interruptible(job: MarginJob, progress) -> pd.DataFrame:
    """:func:`run_margins` on the watched local pool; a signal stops the workers, raises ``Interrupted``."""
    from doa.core.signals import Interrupted, Stop, signal_number, signals_ignored
    from doa.estimator.pool import local_backend, shutdown

    try:
        with local_backend():
            return run_margins(job, progress=progress)
    except (KeyboardInterrupt, Stop, Interrupted) as exc:
        signum = exc.signum if isinstance(exc, Interrupted) else signal_number(exc)
        with signals_ignored():
            shutdown()
        raise Interrupted(signum, text=f"interrupted: margin job {job.name} stopped, {job.out} not written "
                                       "(its estimates keep their finished rays); rerun the same "
                                       "command") from None


def margin_job_file(job: Path, jobs: int | None = None, out: Path | None = None,
                    on_event: Callable[[str, dict], None] | None = None,
                    force: bool = False) -> MarginOutcome:
    """``doa margin JOB``: read a ``[margin]`` job file and run it (another kind of job is an error)."""
    from doa.core.jobfiles import read_job

    kind, table, path = read_job(job)
    if kind != "margin":
        raise JobError(f"{path}: expected a [margin] job, got [{kind}] (run it with doa run)")
    return margin_job(table, path, jobs=jobs, out=str(out) if out else None, on_event=on_event, force=force)


JOB_KINDS["margin"] = margin_job


def run_margins(job: MarginJob, progress: Callable[[int, int, str], None] | None = None) -> pd.DataFrame:
    """Every row of every scan of ``job``, in scan order; also written to ``job.out``.

    Parameters
    ----------
    job : MarginJob
    progress : callable ``(done, total, label)``, optional
        Called as groups of rows finish (one estimate per condition, one bisection per row).

    Returns
    -------
    pandas.DataFrame
        One row per (scan, condition or segment, method, seek, direction); schema in
        :mod:`doa.margin.table`; ``df.attrs["path"]`` is the file written.
    """
    out = Path(job.out)
    tasks, groups = [], []
    for s, scan in enumerate(job.scans):
        if scan.certified and scan.scalar == "x0_scale":
            groups += [(s, cond) for cond in scan.conditions]
        elif scan.certified:
            tasks += [(s, (cond, c), seek) for cond in scan.conditions for c in scan.controllers
                      for seek in scan.seeks]
        else:
            tasks += [(s, m, seek) for m in scan.methods for seek in scan.seeks]
    total, done = len(tasks) + len(groups), 0
    rows: list[tuple[int, dict]] = []
    for s, cond in groups:
        scan = job.scans[s]
        rows += [(s, r) for r in x0_rows(job, scan, cond, out)]
        done += 1
        if progress:
            progress(done, total, f"{scan.name}: {cond.label}")
    if tasks:
        runner = Parallel(n_jobs=job.jobs, return_as="generator", batch_size=1)
        for (s, _, _), r in zip(tasks, runner(delayed(bisect_row)(job, job.scans[s], k, seek)
                                              for s, k, seek in tasks), strict=True):
            rows.append((s, r))
            done += 1
            if progress:
                progress(done, total, f"{job.scans[s].name}: {r['condition']} {r['method']} {r['seek']}")
    rows.sort(key=lambda t: t[0])  # stable: scan order, then the order built
    from doa.margin.table import margin_frame

    return margin_frame([r for _, r in rows], job, out)
