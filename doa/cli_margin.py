"""``doa margin JOB`` and the ``[margin]`` job kind of ``doa run``: run the scans, print the table, draw.

:func:`margin_command` is a typer command function; ``doa/cli.py`` registers it with
``app.command("margin")(handles_errors(margin_command))`` (this module does not import the CLI, so there is
no import cycle).  :func:`margin_job` is the entry :data:`doa.jobs.JOB_KINDS` dispatches ``[margin]`` to.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Optional

import typer

from .errors import JobError

TABLE_COLUMNS = ["margin", "condition", "method", "seek", "decided_by", "threshold", "lo", "hi", "point",
                 "verdict_point", "verdict_fail", "fragile", "status"]


def _progress(quiet: bool):
    if quiet:
        return None
    state = {"t": 0.0, "t0": time.monotonic()}

    def line(done: int, total: int, label: str) -> None:
        now = time.monotonic()
        if done == total or now - state["t"] > 5:
            typer.echo(f"margins {done}/{total} ({now - state['t0']:.0f} s) {label}", err=True)
            state["t"] = now

    return line


def print_margins(df) -> None:
    """Print the rows along x0 or of a scenario; the extra directions as per-condition minimum and median."""
    from .tables import markdown_table

    main = df[df.direction.isna() | (df.direction == "x0")][TABLE_COLUMNS]
    typer.echo(markdown_table(main.astype(object).where(main.notna(), "–")).rstrip())
    extra = df[df.direction.notna() & (df.direction != "x0")]
    if len(extra):
        agg = (extra.groupby(["margin", "condition", "method"], sort=False)
               .agg(directions=("threshold", "size"), min_threshold=("threshold", "min"),
                    median_threshold=("threshold", "median"),
                    not_ok=("status", lambda s: int((s != "ok").sum())),
                    fragile=("fragile", "sum"))
               .reset_index())
        typer.echo("other directions (scale relative to |x0|):")
        typer.echo(markdown_table(agg).rstrip())


def margin_job(table: dict, path: Path, jobs: int | None = None, quiet: bool = False, out: str | None = None,
               **unsupported) -> Path:
    """``doa run`` entry for ``[margin]`` jobs: run, write the Parquet and one figure per scan, print."""
    import dataclasses

    from .margin_figures import write_margin_figures
    from .margin_spec import parse_margin_job
    from .margins import run_margins

    if unsupported:
        raise JobError(f"{path}: {', '.join('--' + k for k in sorted(unsupported))} does not apply to margin "
                       "jobs (they run on the local process pool)")
    job = parse_margin_job(table, Path(path))
    if jobs is not None:
        job = dataclasses.replace(job, jobs=jobs)
    if out is not None:
        job = dataclasses.replace(job, out=str(out))
    t0 = time.perf_counter()
    df = run_margins(job, progress=_progress(quiet))
    wall = time.perf_counter() - t0
    if not quiet:
        print_margins(df)
    res = Path(df.attrs["path"])
    figs = Path(job.figures) if job.figures else res.parent
    labels = {s.name: {m.key: m.label for m in s.scenario.methods}
              for s in job.scans if s.scenario is not None}
    for p in write_margin_figures(df, figs, res.stem, {s.name: s.title for s in job.scans}, labels):
        typer.echo(f"wrote {p}")
    typer.echo(f"wrote {res} ({len(df)} rows, {wall:.1f} s)")
    return res


def margin_command(job: Path = typer.Argument(..., help="Margin job file (jobs/margin-*.toml)."),
                   jobs: Optional[int] = typer.Option(None, help="Override the job's worker count."),
                   out: Optional[Path] = typer.Option(None, help="Override the job's results path."),
                   quiet: bool = typer.Option(False, "--quiet", help="No progress and no table.")):
    """Margins: bisect one scalar per method (x0 scale, stuck position, fault time, limits, reference)."""
    from .jobs import read_job

    kind, table, path = read_job(job)
    if kind != "margin":
        raise JobError(f"{path}: expected a [margin] job, got [{kind}] (run it with doa run)")
    margin_job(table, path, jobs=jobs, quiet=quiet, out=str(out) if out else None)
