"""``doa plot`` and ``doa estimate``'s outputs: the figures of a results file, beside it, and its summary."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from doa.core.errors import DoaError


@dataclass
class EstimateOutputs:
    """What ``doa estimate`` shows: the brief summary, notes, the JSON record, the files written."""

    table: pd.DataFrame
    record: dict
    lines: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def estimate_outputs(df: pd.DataFrame, figures: Path | None, wall_s: float, svg: bool = False,
                     projection: pd.DataFrame | None = None) -> EstimateOutputs:
    """Summarise an estimate; draw its figures into ``figures`` (None: none), named after its file.

    ``svg``: an SVG beside each PNG; ``projection``: the support-search table (summary and figures).
    """
    from doa.figures.domain import figure_stem, write_figures
    from doa.results.metrics import brief, summarize, summary_records

    table = brief(summarize(df, projection=projection))
    notes = lower_bound_notes(df) + belief_notes(df)
    if df.attrs.get("replaced"):
        notes.append(f"{df.attrs['path']} held results of another configuration ({df.attrs['replaced']}); "
                     "they were replaced")
    written = []
    if figures is not None and n_outputs(df) < 2:
        notes.append(f"no output-plane figure: plant {df.plant.iloc[0] if len(df) else '?'} has one output "
                     "(the figures of Figs. 10-12 need two)")
        figures = None
    if figures is not None:  # named after the results file: estimates sharing a folder keep their figures
        written = [p for p in write_figures(df, figures, stem=figure_stem(df.attrs["path"]), svg=svg,
                                            projection=projection) if p.suffix in (".png", ".svg")]
    record = {"path": df.attrs["path"], "rows": len(df), "computed": df.attrs.get("computed", 0),
              "wall_s": round(wall_s, 3), "config_hash": df.attrs["config_hash"],
              "figures": [str(p) for p in written], "summary": summary_records(table)}
    lines = [f"wrote {df.attrs['path']} ({len(df)} rows, {df.attrs.get('computed', 0)} rays computed, "
             f"{wall_s:.1f} s)"] + [f"wrote {p}" for p in written]
    return EstimateOutputs(table, record, lines, notes)


def projection_for(cfg, df: pd.DataFrame, angles: int, say=None,
                   evals: int | None = None) -> pd.DataFrame | None:
    """Return an estimate's support-search table (computed, or reused from beside its file); None for 0."""
    if not angles:
        return None
    import time

    from doa.estimator.projection import project_estimate

    t0 = time.perf_counter()
    points = project_estimate(cfg, df, angles=angles, evals=evals)
    if say is not None:
        made = (points.kind == "member") & (points.source != "sampled")
        say(f"projection: {int(made.sum())} ray searches ({int(points.n_sims.sum())} "
            f"runs) along {angles} output directions, {time.perf_counter() - t0:.1f} s")
    return points


def lower_bound_notes(df: pd.DataFrame) -> list[str]:
    """One note per (fault, controller) with capped rays: its domain size in the table is a lower bound.

    A capped ray converged up to ``r_cap`` without finding the boundary, so any area or volume that counts
    it at ``r_cap`` is a lower bound, not an estimate (a table shows ``5.4e+08`` beside ``6.3e+05``).
    """
    if not len(df) or "status" not in df:
        return []
    out = []
    r_cap = (df.attrs.get("config") or {}).get("r_cap") if isinstance(df.attrs.get("config"), dict) else None
    for (fault, ctl), g in df.groupby(["fault", "controller"], sort=False):
        capped = int((g.status == "capped").sum())
        if capped:
            cap = f" at r_cap = {r_cap:g}" if isinstance(r_cap, (int, float)) else ""
            out.append(f"{ctl} under {fault}: {capped} of {len(g)} rays capped{cap} (no boundary found): its "
                       "area or volume is a lower bound")
    return out


BELIEF_NOTE = ("r_ncr (and the *_over_ncr columns) is the null-controllable bound of the controller's own "
               "admissible set when it is designed for the true fault, of the plant's attainable set "
               "otherwise (believed another fault, or a detection delay): compare those ratio columns only "
               "between rows of the same kind; r_lo, the areas and volumes compare across beliefs")


def belief_notes(df: pd.DataFrame) -> list[str]:
    """Return the note on r_ncr when rows designed for the true fault and for another are shown together."""
    if not len(df) or "believed" not in df or "fault" not in df:
        return []
    knows = (df.believed.astype(object) == df.fault.astype(object))
    if "detection_delay" in df:
        knows &= df.detection_delay.fillna(0).astype(int) == 0
    return [BELIEF_NOTE] if knows.any() and not knows.all() else []


def plot_file(results: Path, out_dir: Path | None = None, svg: bool = False) -> list[Path]:
    """Draw ``results`` and return the files written.

    An estimate: Figs. 10-12 style, one figure per fault; a sweep: its metrics against the swept parameters; a
    ``doa simulate`` file: its trajectory.  Files are named after the results file
    (``doa-<stem>-<fault>.png``, ``<stem>-vs-<param>.png``, ``<stem>.png``), so two results files never
    overwrite each other's figures.  PNG, and SVG beside it with ``svg``; an estimate's support-search table
    (``<stem>.projection.parquet``, :mod:`doa.estimator.projection`) is drawn when it was written for it.
    """
    from doa.results.schema import read_results
    from doa.simulation.files import is_simulation_file

    results = Path(results)
    folder = Path(out_dir) if out_dir is not None else results.parent
    if results.is_file() and is_simulation_file(results):
        from doa.simulation.figures import write_simulation_figures
        from doa.simulation.files import read_simulation

        return list(write_simulation_figures(read_simulation(results), folder, stem=results.stem, svg=svg))
    df = read_results(results)
    if df.attrs.get("sweep_params"):
        from doa.sweep.figures import sweep_stem, write_sweep_figures

        return list(write_sweep_figures(df, folder, stem=sweep_stem(results), svg=svg))
    from doa.figures.domain import figure_stem, write_figures
    from doa.results.support import read_projection

    if n_outputs(df) < 2:
        raise DoaError(f"{results}: the plant has one output; the output-plane figures need two")
    return list(write_figures(df, folder, stem=figure_stem(results), svg=svg,
                              projection=read_projection(results, df.attrs.get("config_hash"))))


def n_outputs(df: pd.DataFrame) -> int:
    """Return the number of output columns ``y_0, y_1, ...`` of an estimate's rows."""
    return sum(1 for c in df.columns if c.startswith("y_") and c[2:].isdigit())
