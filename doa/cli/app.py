"""Command-line interface (typer).  Each command parses its options and calls one library function.

Bad input prints one line ``doa: error: ...`` on stderr and exits with code 2 (``--debug`` shows the
traceback instead).
"""

from __future__ import annotations

import json
import shutil
import sys
import time
from pathlib import Path
from typing import Callable, Optional

import typer

from doa.cli.errors import _fail, _readable_metavars, _state, check_address_space, handles_errors, run
from doa.core.errors import DoaError
from doa.estimator.pool import end_process

_readable_metavars()
app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Domain-of-attraction estimation for FCA-MPC versus standard MPC (over-actuated).")


@app.callback()
def _root(debug: bool = typer.Option(False, "--debug", help="Show tracebacks instead of one-line errors."),
          plants_dir: Optional[list[Path]] = typer.Option(
              None, "--plants-dir", help="Folder of plant files searched before DOA_PLANTS and the shipped "
                                         "plants; repeatable.")):
    """doa: feasible constrained control allocation, MPC, and domains of attraction."""
    from doa.plant.files import set_plants_dirs

    _state["debug"] = debug
    try:
        set_plants_dirs(plants_dir or [])
    except DoaError as exc:
        if debug:
            raise
        _fail(str(exc))


# ------------------------------------------------------------------------------------------ plants


@app.command("plants")
@handles_errors
def plants_cmd():
    """List the plants on the search path (--plants-dir, DOA_PLANTS, shipped) with their source and faults."""
    from doa.cli.text import plants_listing

    lines, bad = plants_listing()
    for line in lines:
        typer.echo(line)
    for msg in bad:  # every file is listed first; an invalid one is an error line each, exit code 2
        typer.echo(f"doa: error: {msg}", err=True)
    if bad:
        raise typer.Exit(2)


@app.command("jobs")
@handles_errors
def jobs_cmd():
    """List the shipped job files (run one with doa run NAME): name, kind, first line of its comment."""
    from doa.cli.text import jobs_listing

    for line in jobs_listing():
        typer.echo(line)


@app.command("plant")
@handles_errors
def plant_cmd(name: str = typer.Argument(..., help="Plant name (see doa plants) or path to a plant file."),
              as_json: bool = typer.Option(False, "--json", help="Print the plant as JSON.")):
    """Show a plant: discrete-time A, B_v, C, B, sampling time, states, limits and faults."""
    from doa.cli.text import plant_description
    from doa.plant.model import load_plant

    p = load_plant(name)
    if as_json:
        typer.echo(json.dumps(p.to_dict(), indent=2))
        return
    for line in plant_description(p):
        typer.echo(line)


@app.command("simulate")
@handles_errors
def simulate_cmd(
    plant: str = typer.Option("mimo2x5", help="Plant name or path."),
    fault: Optional[str] = typer.Option(None, help="Fault scenario (default: the plant's first)."),
    controller: str = typer.Option("fca", help="Controller name (fca, standard, ...)."),
    x0: Optional[str] = typer.Option(None, help="Initial state, comma-separated (n values)."),
    y0: Optional[str] = typer.Option(None, help="Initial output instead: x0 = C⁺ y0 (default 0.1 on each "
                                                "output)."),
    steps: int = typer.Option(200, min=1, help="Number of samples."),
    target: Optional[str] = typer.Option(None, help="standard MPC input target: steady (default) or zero."),
    out: Path = typer.Option(Path("results/simulate.parquet"), help="Trajectory Parquet file."),
    figure: bool = typer.Option(True, "--figure/--no-figure", help="Write the figure beside the Parquet."),
    force: bool = typer.Option(False, "--force", help="Allow more than 1000000 steps and replacing a file "
                               "that is not a doa simulation file."),
):
    """Simulate one closed loop; write the trajectory (Parquet, 1-based columns, metadata) and its figure."""
    from doa.simulation.files import simulate_to_file

    summary, written = simulate_to_file(plant, fault, controller, x0, y0, steps, target, out, figure, force)
    typer.echo(summary)
    for pth in written:
        typer.echo(f"wrote {pth}")


def _progress_runner(quiet: bool):
    """Return a progress callback: a rich bar with elapsed time and ETA on a terminal, else plain lines."""
    from doa.cli.display import PlainProgress, Rate, rich_progress

    if quiet:
        return None, None, None
    if sys.stderr.isatty():
        prog, task, rate = rich_progress(), {}, Rate()

        def cb(done, total):
            per_s, _ = rate(done)
            if not task:
                prog.start()
                task["id"] = prog.add_task("rays", total=None, count="", rate="")
            prog.update(task["id"], count=f"{done}/{total}", rate=f"{per_s:.1f}/s")

        def work(done, total):  # the bar and its ETA follow the work (cost units), not the count
            prog.update(task["id"], completed=done, total=total)

        return cb, work, prog
    plain = PlainProgress()

    def lines(done, total):
        text = plain.line(done, total)
        if text:
            typer.echo(text, err=True)

    return lines, plain.work, None


def print_table(df, terminal: bool | None = None) -> None:
    """Print a summary: rich tables within 100 columns on a terminal (keys repeated), else Markdown."""
    from rich.console import Console

    from doa.cli.display import TABLE_WIDTH, rich_tables

    if not (sys.stdout.isatty() if terminal is None else terminal):
        from doa.results.tables import markdown_table

        typer.echo(markdown_table(df).rstrip())
        return
    width = min(shutil.get_terminal_size((TABLE_WIDTH, 24)).columns, TABLE_WIDTH)
    console = Console(width=width, soft_wrap=False, force_terminal=terminal)
    for table in rich_tables(df, width):
        console.print(table)


def _json_out(data) -> None:
    typer.echo(json.dumps(data, indent=2, allow_nan=False))


def _run_estimate(cfg, figures: Optional[Path], quiet: bool, as_json: bool = False, svg: bool = False,
                  projection: int = 0, projection_evals: Optional[int] = None):
    from doa.estimator.batch import estimate

    cb, work, prog = _progress_runner(quiet)
    t0 = time.perf_counter()
    try:
        df = estimate(cfg, progress=cb, work=work, notes=lambda text: typer.echo(f"note: {text}", err=True))
    finally:
        if prog is not None:
            prog.stop()
    from doa.cli.plot import estimate_outputs, projection_for  # pandas, matplotlib: after the search

    say = None if quiet else lambda t: typer.echo(t, err=True)
    points = projection_for(cfg, df, projection, say, projection_evals)
    res = estimate_outputs(df, figures, time.perf_counter() - t0, svg=svg, projection=points)
    for note in res.notes:
        typer.echo(f"note: {note}", err=True)
    if as_json:
        _json_out(res.record)
        return df
    if not quiet:
        print_table(res.table)
    for line in res.lines:
        typer.echo(line)
    return df


@app.command("estimate")
@handles_errors
def estimate_cmd(
    plant: str = typer.Option("mimo2x5", help="Plant name or path."),
    fault: Optional[list[str]] = typer.Option(None, help="Fault scenario; repeatable (default: all)."),
    controller: Optional[list[str]] = typer.Option(
        None, help="Controller: an estimable registered name, all (every estimable one) or both (fca and "
                   "standard); repeatable (default: fca and standard)."),
    rays: str = typer.Option("grid:32", help="grid:K (output plane), sphere:K or strata:K (state space)."),
    outputs: Optional[str] = typer.Option(None, help="Two output indices i,j for grid rays (default 0,1)."),
    directions: Optional[Path] = typer.Option(None, help="State directions (.npy/.csv), one per row."),
    tol: float = typer.Option(1e-3, help="Relative bracket width: stop when r_hi - r_lo <= tol r_hi."),
    jobs: int = typer.Option(2, help="Worker processes at most (started only for more than ~2 s of rays)."),
    seed: int = typer.Option(0, help="Seed of every random choice (sphere rays)."),
    max_steps: int = typer.Option(2000, help="Step budget of one simulation."),
    out: Optional[Path] = typer.Option(None, help="Results Parquet (default under results/)."),
    figure: bool = typer.Option(True, "--figure/--no-figure",
                                help="Write the projected figures beside the Parquet."),
    backend: str = typer.Option("loky", help="loky (local processes) or dask."),
    scheduler: Optional[str] = typer.Option(None, help="Dask scheduler address for --backend dask."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress and no summary table."),
    force: bool = typer.Option(False, "--force", help="Allow > 100000 rays; replace a non-results file."),
    as_json: bool = typer.Option(False, "--json", help="Print the outcome and summary as one JSON object."),
    believed_fault: Optional[str] = typer.Option(None, help="Fault the controllers are designed for "
                                                 "(default: each --fault, known at once)."),
    detection_delay: int = typer.Option(0, help="Samples of the 'none' design before the believed one."),
    rates: bool = typer.Option(False, "--rates", help="Apply the faults' rate limits in the closed loop."),
    disturbance: Optional[list[str]] = typer.Option(None, help="Disturbance set of the plant; repeatable."),
    disturbance_scale: float = typer.Option(1.0, help="Scale of the --disturbance sets about the origin."),
    true_plant: Optional[str] = typer.Option(None, help="Plant the loop runs on (designed on --plant)."),
    projection: int = typer.Option(0, help="True 2-D projection: support search along K output directions."),
    refine: int = typer.Option(0, help="Grid rays: add at most M rays where the boundary is uncertain."),
    svg: bool = typer.Option(False, "--svg", help="Write an SVG beside each PNG figure."),
):
    """Estimate domains of attraction by bisection over rays; write Parquet, figures and a summary."""
    from doa.controllers import resolve_controllers
    from doa.estimator.batch import CONTROLLER_CHOICES, EstimateConfig
    from doa.estimator.rays import parse_outputs

    controllers = resolve_controllers(controller or CONTROLLER_CHOICES, "--controller")
    cfg = EstimateConfig(plant=plant, faults=tuple(fault or ()), controllers=controllers, rays=rays,
                         outputs=parse_outputs(outputs), directions=str(directions) if directions else None,
                         tol=tol, seed=seed, max_steps=max_steps, jobs=jobs, out=str(out) if out else None,
                         backend=backend, scheduler=scheduler, force=force,
                         believed=believed_fault, detection_delay=detection_delay, rates=rates,
                         disturbances=tuple(disturbance or ()), disturbance_scale=disturbance_scale,
                         true_plant=true_plant, refine=refine)
    if "all" in (controller or ()):  # a controller refused for this plant and fault is skipped, with a note
        from doa.estimator.config import without_refused
        cfg, skipped = without_refused(cfg)
        for text in skipped:
            typer.echo(f"note: {text}", err=True)
    if projection:  # a bad count is refused before the search
        from doa.estimator.projection import check_angles

        check_angles(projection, "--projection")
    folder = Path(cfg.out).parent if cfg.out else Path("results")  # default results paths are in results/
    _run_estimate(cfg, folder if figure else None, quiet or as_json, as_json, svg=svg, projection=projection)


def _job_events(quiet: bool) -> Callable[[str, dict], None]:
    """Build the ``on_event`` callback of jobs: one line on stderr per finished run (margins every 5 s)."""
    from doa.cli.text import event_line

    last = [0.0]

    def on_event(kind: str, ev: dict) -> None:
        if quiet:
            return
        if kind == "margin" and not (ev["done"] == ev["total"] or time.monotonic() - last[0] > 5):
            return
        last[0] = time.monotonic()
        line = event_line(kind, ev)
        if line is not None:
            typer.echo(line, err=True)

    return on_event


def _show_outcome(kind: str, res, quiet: bool) -> None:
    """Print what a sweep, scenario or margin job returned: its tables (unless quiet), the files written."""
    from doa.cli.text import outcome_lines

    for line in outcome_lines(kind, res, quiet):
        typer.echo(line)


@app.command("run")
@handles_errors
def run_cmd(job: Path = typer.Argument(..., help="Job file, or the name of a shipped job (see doa jobs)."),
            jobs: Optional[int] = typer.Option(None, help="Override the job's worker count."),
            out: Optional[Path] = typer.Option(None, help="Override the job's results path."),
            backend: Optional[str] = typer.Option(None, help="Override the job's backend: loky or dask."),
            scheduler: Optional[str] = typer.Option(None, help="Dask scheduler address (tcp://HOST:PORT)."),
            quiet: bool = typer.Option(False, "--quiet", help="No progress and no summary table."),
            force: bool = typer.Option(False, "--force", help="Allow more rays or sweep points than the "
                                       "limits; replace a file that is not a doa results file of this kind."),
            figure: bool = typer.Option(True, "--figure/--no-figure", help="[estimate] jobs: write the "
                                        "projected figures (to the job's figures folder, else beside the "
                                        "Parquet).")):
    """Run a batch job file; a rerun computes only the rows not yet stored."""
    from doa.core import jobfiles
    from doa.estimator import jobs as jobmod
    from doa.margin import job as _margin_job  # noqa: F401  (registers the [margin] job kind)
    from doa.simulation import scenario_jobs  # noqa: F401  (registers the [scenario] job kind)
    from doa.sweep import sweeps  # noqa: F401  (registers the [sweep] job kind)

    kind, table, path = jobfiles.read_job(job)
    if kind == "estimate":
        cfg, figures = jobmod.estimate_config(table, path, jobs=jobs, out=str(out) if out else None,
                                              backend=backend, scheduler=scheduler, force=force or None)
        folder = Path(figures) if figures else (Path(cfg.out).parent if cfg.out else Path("results"))
        opts = jobmod.estimate_options(table, path)
        _run_estimate(cfg, folder if figure else None, quiet, **opts)  # figures by default, as doa estimate
        return
    overrides = {k: v for k, v in (("out", str(out) if out else None), ("backend", backend),
                                   ("scheduler", scheduler)) if v is not None}
    if force:  # every kind: replacing a file that is not its kind's results file (sweeps: more points)
        overrides["force"] = True
    res = jobfiles.JOB_KINDS[kind](table, path, jobs=jobs, on_event=_job_events(quiet), **overrides)
    _show_outcome(kind, res, quiet)


@app.command("plot")
@handles_errors
def plot_cmd(results: Path = typer.Argument(..., help="Parquet written by doa estimate, run or simulate."),
             out_dir: Optional[Path] = typer.Option(None, help="Folder for the figures (default: beside the "
                                                              "results file)."),
             svg: bool = typer.Option(False, "--svg", help="Write an SVG beside each PNG.")):
    """Figs. 10-12 (one figure per fault, NCR bounds dashed), a sweep's metrics, or a simulation's trajectory.

    The files are named after the results file, so two results files never overwrite each other's figures.
    """
    from doa.cli.plot import plot_file

    for pth in plot_file(results, out_dir, svg=svg):
        typer.echo(f"wrote {pth}")


@app.command("summarize")
@handles_errors
def summarize_cmd(results: Path = typer.Argument(..., help="Results Parquet written by doa estimate/run."),
                  as_json: bool = typer.Option(False, "--json", help="Print the table as JSON records.")):
    """Domain sizes per swept parameter, fault and controller: volume or area ratios with CIs, per-ray ratios.

    The columns are those of the README's metrics table (``doa.results.metrics.summarize``).
    """
    from doa.results.metrics import summarize_file, summary_records

    table = summarize_file(results)
    from doa.cli.plot import belief_notes
    from doa.results.schema import read_results

    for note in belief_notes(read_results(results)):
        typer.echo(f"note: {note}", err=True)
    if as_json:
        _json_out(summary_records(table))
    else:
        print_table(table)


@app.command("report")
@handles_errors
def report_cmd(out: Path = typer.Option(Path("reports/REPORT.md"), help="Report Markdown file."),
               figures: Optional[Path] = typer.Option(None,
                                                      help="Figure folder (default: beside the report)."),
               jobs: int = typer.Option(2, help="Workers for the Figs. 10-12 estimate if it must be run.")):
    """Build the reproduction report from stored results (running the jobs whose results are missing)."""
    from doa.report.build import build_report

    def on_event(kind: str, ev: dict) -> None:  # a job whose results are missing is run first
        typer.echo(f"running {ev['job']} ({ev['out']} is missing)", err=True)

    typer.echo(f"wrote {build_report(out, figures, jobs=jobs, on_event=on_event)}")


@app.command("bench")
def bench_cmd(short: bool = typer.Option(False, "--short", help="CI mode: fewer states, the smoke job."),
              as_json: bool = typer.Option(False, "--json", help="Print the figures as one JSON object."),
              memory_rays: Optional[int] = typer.Option(None, help="Rays of the peak-memory run (0: skip)."),
              walls: bool = typer.Option(True, "--walls/--no-walls", help="Run the wall-time runs.")):
    """Benchmarks: step times (vs piqp and cvxpy), estimate wall times with 1 and 2 jobs, peak memory."""
    from doa.bench.run import format_table, run_bench

    res = run_bench(short, memory_rays, walls)
    typer.echo(json.dumps(res, indent=1) if as_json else format_table(res))


@app.command("margin")
@handles_errors
def margin_cmd(job: Path = typer.Argument(..., help="Margin job file (jobs/margin-*.toml)."),
               jobs: Optional[int] = typer.Option(None, help="Override the job's worker count."),
               out: Optional[Path] = typer.Option(None, help="Override the job's results path."),
               quiet: bool = typer.Option(False, "--quiet", help="No progress and no table."),
               force: bool = typer.Option(False, "--force", help="Allow replacing a non-margin file.")):
    """Margins: bisect one scalar per method (x0 scale, stuck position, fault time, limits, reference)."""
    from doa.margin.job import margin_job_file

    _show_outcome("margin", margin_job_file(job, jobs, out, _job_events(quiet), force), quiet)


def main():
    """Console-script entry point: address-space check, the command, no interpreter teardown (end_process)."""
    try:
        check_address_space()
        status = run(app)
    except SystemExit as exc:
        end_process(exc.code)
    end_process(status)
