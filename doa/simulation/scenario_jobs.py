"""The ``[scenario]`` job kind: simulate a scenario's methods, write the records, tables and figures.

Kept apart from :mod:`doa.simulation.scenarios` (the simulation and its classification) so that the figures
(:mod:`doa.simulation.scenario_figures`, which use the classification) are imported only by the job, never by
the scenario code itself.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import pandas as pd

from doa.core.errors import JobError
from doa.core.jobfiles import JOB_KINDS, job_path
from doa.core.outputs import claim
from doa.simulation.scenario_figures import scenario_figures
from doa.simulation.scenarios import parse_scenario, run_scenario, scenario_tables, write_scenario

# ------------------------------------------------------------------------------------------ job kind


@dataclass(frozen=True)
class ScenarioOutcome:
    """What a ``[scenario]`` job produced: the records, their file, the tables and the figures written."""

    path: Path
    records: pd.DataFrame
    tables: dict[str, pd.DataFrame]
    figures: tuple[Path, ...] = ()


def run_scenario_job(table: dict, path: Path, jobs=None, out: str | None = None,
                     on_event: Callable[[str, dict], None] | None = None, **unsupported) -> ScenarioOutcome:
    """``doa run`` entry for ``[scenario]`` jobs: simulate, write the records and the figures.

    ``out`` overrides the job's results path; a scenario runs in one process, so ``backend`` and
    ``scheduler`` are errors rather than silently ignored.  Progress goes to ``on_event`` (see
    :func:`run_scenario`); the caller shows the returned tables.  The figures go to the job's ``figures``
    folder when it names one.
    """
    force = bool(unsupported.pop("force", False))
    if unsupported:
        flags = ", ".join("--" + k for k in sorted(unsupported))
        raise JobError(f"{path}: {flags} does not apply to scenario jobs (they run in one process)")
    sc = parse_scenario(table, Path(path))
    if out is not None:
        sc = replace(sc, out=str(out))
    folder = None
    if table.get("figures"):
        folder = job_path(Path(path), table["figures"], "scenario.figures", output=True)
    with claim(sc.out, "scenario", force) as target:  # lock, replace rules and signals, before any run
        sc = replace(sc, out=str(target))
        df = run_scenario(sc, on_event)
        written = write_scenario(df, sc)
        figures = tuple(scenario_figures(df, sc, folder)) if folder else ()
    return ScenarioOutcome(written, df, scenario_tables(df, sc), figures)


JOB_KINDS["scenario"] = run_scenario_job
