"""Every claim of the paper (abstract, §1, §3.3, §4, §5), judged from the measurements, with its margin.

Data in, verdicts out.  :class:`Evidence` bundles what the report measured: the scenario tables of Examples 1
and 2 at the paper's point and at the factor-2 neighbours of their scalar (x0 ×½ and ×2, reference period
×½ and ×2), the margin results (:mod:`doa.margin.job`), the Figs. 10-12 estimates (slice, projection, matched
weight) and the sweeps.  :func:`claims` returns one :class:`Claim` per statement of the paper:

* ``verdict`` — ``yes`` / ``no`` / ``partly`` at the paper's point (the report's Examples as run);
* ``margin`` — the parameter range over which that verdict holds, read from the margin results (the
  threshold where a method's verdict flips) or from the factor-2 runs and the sweeps;
* ``fragile`` — the verdict flips within a factor 2 of the chosen point (a margin row flagged ``fragile``,
  or a different verdict at ×½ or ×2); ``None`` when the claim has no scalar to vary (a property that
  holds by construction).

:func:`summary` writes the report's summary sentence from the table (counts, fragile rows), never the
reverse.  The claims themselves are in :mod:`doa.report.claims_examples` (Examples 1-2) and
:mod:`doa.report.claims_domain` (domains of attraction and the abstract's general statements).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd


def fmt(v, digits=4) -> str:
    """Format a measured number for a table: ``digits`` significant digits, NaN and None as a dash."""
    if isinstance(v, str):
        return v
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    return f"{v:.{digits}g}"


@dataclass
class Claim:
    """One claim of the paper, the verdict at its point, what was measured and the margin of the verdict."""

    where: str
    claim: str
    verdict: str  # "yes" | "no" | "partly"
    measured: str
    margin: str
    fragile: bool | None = None
    note: str = ""

    @property
    def reproduced(self) -> str:
        """The verdict (the name the first claims table used)."""
        return self.verdict


@dataclass
class Evidence:
    """What the claims are judged from (every field computed by the report from stored results).

    ``ex1`` maps an x0 scale (0.5, 1, 2) to the Example 1 tables (``scenario_tables``: keys "1", "2", "3");
    ``ex2`` a reference period (s) to the Example 2 table (key "E2"); ``stuck5`` the Table 3 of the -5° run;
    ``margins`` the rows of every margin file; ``slice``/``projection`` the Figs. 10-12 estimates with the
    matched-weight FCA-MPC as controller ``fca-lq``; ``support`` the projection's support-search tables
    (:mod:`doa.estimator.projection`; ``fca-lq`` likewise), None when not computed; ``sweeps`` the summaries
    of the horizon and stuck sweeps; ``volumes`` vol(P)/vol(AMS); ``regions`` the Fig. 9 polygons.
    """

    ex1: dict
    ex2: dict
    margins: pd.DataFrame
    stuck5: pd.DataFrame | None = None
    slice: pd.DataFrame | None = None
    projection: pd.DataFrame | None = None
    support: pd.DataFrame | None = None
    sweeps: dict = field(default_factory=dict)
    volumes: pd.DataFrame | None = None
    regions: list = field(default_factory=list)
    point_x0: float = 1.0
    point_period: float = 20.0


def row(tab: pd.DataFrame, key: str) -> pd.Series:
    """Return the row of method ``key`` in a scenario table."""
    return tab[tab.key == key].iloc[0]


# ------------------------------------------------------------------------------------------ margins

SCALAR_TEXT = {
    "x0_scale": "x0 ×",
    "limit_scale": "limits ×",
    "stuck_position": "stuck at",
    "event_time": "stick at",
    "ref_period": "period",
    "ref_radius": "radius",
}


class Margins:
    """The margin rows along x0 (or of a scenario) and the extra directions, looked up by scan and method."""

    def __init__(self, df: pd.DataFrame):
        df = df if len(df) else pd.DataFrame(columns=["margin", "direction", "method", "condition", "seek"])
        main = df.direction.isna() | (df.direction == "x0")
        self.main, self.extra = df[main], df[~main]

    def get(self, scan: str, method: str, condition: str | None = None, seek: str | None = None):
        """Return the row of ``scan`` for ``method`` (and condition, seek), or None."""
        m = self.main
        sel = (m.margin == scan) & (m.method == method)
        if condition is not None:
            sel &= m.condition == condition
        if seek is not None:
            sel &= m.seek == seek
        hit = m[sel]
        return hit.iloc[0] if len(hit) else None

    def directions(self, condition: str, method: str) -> np.ndarray:
        """Thresholds of the extra directions of an x0 scan (NaN where not ok)."""
        e = self.extra
        part = e[(e.condition == condition) & (e.method == method)].sort_values("direction")
        return np.where(part.status == "ok", part.threshold.to_numpy(float), np.nan)


def range_text(r) -> str:
    """Return the range over which a method's verdict holds, e.g. ``x0 × ≤ 1.08``."""
    if r is None:
        return "not measured"
    name = SCALAR_TEXT.get(r.scalar, r.scalar)
    unit = "" if r.unit in ("× x0", "× limits", "") else f" {r.unit}"
    if r.status == "beyond_range":
        return f"{name} {'≤' if r.seek == 'largest' else '≥'} {fmt(r.threshold, 3)}{unit} (end of the range)"
    if r.status == "fails_everywhere":
        lo, hi = fmt(r.lo, 3), fmt(r.hi, 3)
        return f"nowhere in {name} {lo} … {hi}{unit}"
    if not np.isfinite(r.threshold):
        return str(r.status).replace("_", " ")
    op = "≤" if r.seek == "largest" else "≥"
    extra = "" if r.status == "ok" else f" ({r.status})"
    return f"{name} {op} {fmt(r.threshold, 3)}{unit}{extra}"


def interval_text(rows) -> str:
    """Return a two-sided holding interval from a (largest, smallest) pair of rows."""
    big, small = rows
    if big is None or small is None:
        return range_text(big or small)
    name = SCALAR_TEXT.get(big.scalar, big.scalar)
    unit = "" if big.unit in ("× x0", "× limits", "") else f" {big.unit}"
    return f"{name} {fmt(small.threshold, 3)} … {fmt(big.threshold, 3)}{unit}"


def any_fragile(rows) -> bool | None:
    """Return True when any row is fragile, None when no row says (all missing or undefined)."""
    flags = [
        bool(r.fragile) for r in rows if r is not None and r.fragile is not None and not pd.isna(r.fragile)
    ]
    return any(flags) if flags else None


def factor2(verdicts: dict) -> bool | None:
    """Fragile from verdicts at the point and its factor-2 neighbours: ``{scale: verdict}``."""
    vals = [v for v in verdicts.values() if v is not None]
    return None if len(vals) < 2 else len(set(vals)) > 1


def at_scales(verdicts: dict, unit: str = "x0 ×", suffix: str = "") -> str:
    """``x0 ×0.5: yes, x0 ×1: no, x0 ×2: no`` (the verdict at each measured scale)."""
    return ", ".join(f"{unit}{fmt(s, 3)}{suffix}: {v}" for s, v in sorted(verdicts.items()))


# ------------------------------------------------------------------------------------------ summary


def summary(rows: list[Claim]) -> str:
    """Return the report's summary sentence, computed from the claims table."""
    n = len(rows)
    count = {v: sum(c.verdict == v for c in rows) for v in ("yes", "partly", "no")}
    num = {id(c): f"C{i + 1}" for i, c in enumerate(rows)}

    def ids(sel):
        return ", ".join(num[id(c)] for c in sel) or "none"

    fragile = [c for c in rows if c.fragile]
    firm_yes = [c for c in rows if c.verdict == "yes" and c.fragile is not True]
    firm_no = [c for c in rows if c.verdict == "no" and c.fragile is not True]
    text = (
        f"Of the paper's {n} claims (C1-C{n} below), {count['yes']} hold at the paper's point, "
        f"{count['partly']} hold in part and {count['no']} do not; {len(fragile)} of these verdicts are "
        f"fragile, flipping within a factor 2 of the chosen point ({ids(fragile)}).  Firm (not fragile) "
        f"confirmations: {len(firm_yes)} ({ids(firm_yes)}); firm refutations: {len(firm_no)} "
        f"({ids(firm_no)})."
    )
    return text
