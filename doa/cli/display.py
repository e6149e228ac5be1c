"""What the command line shows while and after an estimate runs: progress and summary tables.

These build text and rich renderables; only :mod:`doa.cli.app` writes them to the terminal.  The progress
counts ray searches, one per (ray, controller, fault); its ETA comes from the estimate's work in units of
CPU cost (:data:`doa.estimator.config.RAY_COST` per controller's ray), because the rays go out largest first
(standard MPC's, 2-3x FCA's, before FCA's): a rate of searches alone would overstate the time left.
"""

from __future__ import annotations

import time

import numpy as np

PROGRESS_LABEL = "searches (rays × controllers × faults)"
PLAIN_EVERY = 10.0  # seconds between plain progress lines (not a terminal)
TABLE_WIDTH = 100  # columns of the summary table on a terminal (at most)


def rich_progress():
    """Return a (not yet started) rich progress bar: label, bar, done/total, rate, elapsed, ETA.

    Its task's ``completed``/``total`` are the work (cost units, for the bar and the ETA); the field
    ``count`` shows the searches.
    """
    from rich.progress import (
        BarColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return Progress(TextColumn(PROGRESS_LABEL), BarColumn(), TextColumn("{task.fields[count]}"),
                    TextColumn("{task.fields[rate]}"), TextColumn("elapsed"), TimeElapsedColumn(),
                    TextColumn("ETA"), TimeRemainingColumn(), transient=False)


class Rate:
    """Searches per second since the first report (rays stored before the run do not count)."""

    def __init__(self):
        self.t0 = time.monotonic()
        self.d0: int | None = None

    def __call__(self, done: int) -> tuple[float, float]:
        """Return ``(rate, elapsed seconds)`` after ``done`` searches."""
        if self.d0 is None:
            self.d0 = done
        elapsed = time.monotonic() - self.t0
        return ((done - self.d0) / elapsed if elapsed > 0 else 0.0), elapsed


class PlainProgress:
    """Progress as a line every :data:`PLAIN_EVERY` seconds and at the end (for logs and pipes)."""

    def __init__(self):
        self.rate, self.cost_rate = Rate(), Rate()
        self.cost: tuple[float, float] | None = None
        self.last = float("-inf")  # the first report is shown at once

    def work(self, done: float, total: float) -> None:
        """Record the work done (cost units), which the ETA is computed from."""
        self.cost_rate(done)
        self.cost = (done, total)

    def eta(self, done: int, total: int) -> float | None:
        """Seconds left: from the work rate when known, else from the rate of searches."""
        if self.cost is not None:
            (c_done, c_total), (rate, _) = self.cost, self.cost_rate(self.cost[0])
            return (c_total - c_done) / rate if rate > 0 else None
        rate, _ = self.rate(done)
        return (total - done) / rate if rate > 0 else None

    def line(self, done: int, total: int) -> str | None:
        """Return the line to show now, or None."""
        _, elapsed = self.rate(done)
        now = time.monotonic()
        if done != total and now - self.last <= PLAIN_EVERY:
            return None
        self.last = now
        left = self.eta(done, total) if done < total else None
        eta = f", ETA {left:.0f} s" if left is not None else ""
        return f"{PROGRESS_LABEL}: {done}/{total} ({elapsed:.0f} s elapsed{eta})"


def cell(v) -> str:
    """Format one summary value compactly (4 significant digits, NaN as a dash)."""
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (float, np.floating)):
        if np.isnan(v):
            return "–"
        text = f"{v:.4g}"
        return text.replace("e+0", "e").replace("e-0", "e-").replace("e+", "e")  # 2.452e5, not 2.452e+05
    return str(v)


def rich_tables(df, width: int = TABLE_WIDTH) -> list:
    """Return a summary DataFrame as rich tables that each fit ``width`` columns.

    Columns that do not fit go to a further table, with the key columns (up to ``controller``) repeated,
    so a wide summary folds into blocks that read like the Markdown table, not into wrapped cells.
    """
    from rich.table import Table

    cols = [str(c) for c in df.columns]
    cells = {c: [cell(v) for v in df[c]] for c in df.columns}
    need = {str(c): max([len(str(c))] + [len(x) for x in cells[c]]) + 3 for c in df.columns}  # pad, rule
    nkey = cols.index("controller") + 1 if "controller" in cols else 1
    keys, groups = cols[:nkey], [[]]
    base = sum(need[k] for k in keys) + 1
    used = base
    for c in cols[nkey:]:
        if groups[-1] and used + need[c] > width:
            groups.append([])
            used = base
        groups[-1].append(c)
        used += need[c]
    tables = []
    for group in groups:
        table = Table(show_lines=False, pad_edge=False)
        chosen = [df.columns[cols.index(c)] for c in keys + group]
        for col in chosen:
            numeric = df[col].dtype.kind in "fiu"
            table.add_column(str(col), overflow="fold", justify="right" if numeric else "left")
        for i in range(len(df)):
            table.add_row(*(cells[col][i] for col in chosen))
        tables.append(table)
    return tables
