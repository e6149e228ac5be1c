"""Parts of the report against their definitions: the README's assumptions table, the cost of a segment
(an unstable run costs infinity), "significantly degraded" (J_s more than 10 % above the better constrained
scheme, or the QP scheme alone unstable), and the event lines of a scenario section."""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd

from doa.report.claims_domain import SIGNIFICANT, _degraded
from doa.report.claims_examples import SEGS, _cost
from doa.report.sections import _event_text, assumptions_table
from doa.simulation.runs import Event

README = Path(__file__).resolve().parents[2] / "README.md"


def test_the_assumptions_table_is_the_readmes_verbatim():
    text = README.read_text()
    section = text.split("## Assumptions", 1)[1].split("\n## ", 1)[0]
    rows = [ln for ln in section.splitlines() if ln.startswith("|")]
    assert assumptions_table(README) == "\n".join(rows) + "\n" and len(rows) > 3


def _seg(J):
    return pd.Series({"stability": "stable" if math.isfinite(J) else "unstable", "J_s": J})


def test_a_segment_costs_its_J_s_and_an_unstable_one_infinity():
    assert _cost(_seg(2.5)) == 2.5
    assert _cost(pd.Series({"stability": "unstable", "J_s": 1.0})) == math.inf
    assert _cost(pd.Series({"stability": "failed:solver", "J_s": 1.0})) == math.inf
    assert _cost(pd.Series({"stability": "stable", "J_s": float("nan")})) == math.inf


def _tables(qp: float, fca: float = 1.0, standard: float = 1.2) -> dict:
    tab = pd.DataFrame([{"key": k, **_seg(J)} for k, J in (("qp", qp), ("fca", fca), ("standard", standard))])
    return {k: tab for _, k in SEGS}


def test_degraded_is_ten_percent_above_the_better_constrained_scheme():
    assert not _degraded(_tables(qp=1.0 * (1 + SIGNIFICANT) - 1e-9))
    assert _degraded(_tables(qp=1.0 * (1 + SIGNIFICANT) + 1e-9))
    assert _degraded(_tables(qp=math.inf))  # QP unstable while both constrained schemes are stable
    assert not _degraded(_tables(qp=math.inf, fca=math.inf, standard=math.inf))  # everyone unstable


def test_event_lines_name_the_kind_the_fault_the_actuator_and_the_time():
    assert _event_text(Event(500, "fault", fault="tighter"), 0.05) == "fault(tighter) at 25 s"
    assert _event_text(Event(600, "stick", actuator=4), 0.05) == "stick(u5) at 30 s"
