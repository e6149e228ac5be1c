"""Margins: each claim's scalar bisected per method, so a verdict comes with the range over which it holds.

:func:`run_margins` runs every scan of a ``[margin]`` job (:mod:`doa.margin_spec`) and writes one Parquet
file (:mod:`doa.margin_table`).  A fixed fault is decided by the estimator's certificates (the x0 scale is a
domain of attraction along one ray, :mod:`doa.margin_estimate`; a fault parameter at a fixed x0 by certified
runs), a scenario by simulation and segment classification; the probes, the bisection and the choices the
issue leaves open are documented in :mod:`doa.margin_probes`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import pandas as pd
from joblib import Parallel, delayed

from .margin_estimate import x0_rows
from .margin_probes import CertifiedProbe, Flip, ScenarioProbe, bisect_row, factor2, find_flip
from .margin_spec import SCALARS, MarginError, MarginJob, parse_margin_job, read_margin_job
from .margin_table import MARGIN_SCHEMA, read_margins

__all__ = ["CertifiedProbe", "Flip", "MARGIN_SCHEMA", "MarginError", "MarginJob", "SCALARS", "ScenarioProbe",
           "bisect_row", "factor2", "find_flip", "parse_margin_job", "read_margin_job", "read_margins",
           "run_margins"]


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
        :mod:`doa.margin_table`; ``df.attrs["path"]`` is the file written.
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
    from .margin_table import margin_frame

    return margin_frame([r for _, r in rows], job, out)
