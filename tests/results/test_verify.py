"""The row rules of a results file (doa.results.verify) on a real estimate and on corrupted copies of it.

A small real estimate passes every rule; each corruption below breaks one rule, and that rule (the first one
broken) is the one named, by :func:`row_problems` for the row and by :func:`check_rows` in its error.
"""

from __future__ import annotations

import numpy as np
import pytest

from doa import EstimateConfig, estimate
from doa.core.errors import ResultsError
from doa.core.outcomes import CAPPED, NO_EQUILIBRIUM, ORBIT_HEURISTIC
from doa.results.verify import (
    FIXED,
    LEGACY_FIXED,
    PRE_DECIDED_FIXED,
    check_rows,
    expected_columns,
    row_problems,
)

TOL = 0.1


@pytest.fixture(scope="module")
def real(tmp_path_factory):
    """Rows of a real estimate (mimo2x5, stuck actuator, FCA-MPC, four grid rays) and its output matrix."""
    out = tmp_path_factory.mktemp("verify") / "v.parquet"
    df = estimate(EstimateConfig(plant="mimo2x5", faults=("stuck",), controllers=("fca",), rays="grid:4",
                                 tol=TOL, jobs=1, out=str(out)))
    return df.reset_index(drop=True), np.asarray(df.attrs["output_matrix"], float)


def _set(col, fn):
    def apply(df):
        df.loc[1, col] = fn(df.loc[1])
    return apply


def _capped(df):
    df.loc[1, ["status", "r_hi", "r_ncr"]] = [CAPPED, np.inf, np.inf]
    df.loc[1, [c for c in df if c.startswith("yncr_")]] = np.nan


def _many(**values):
    def apply(df):
        for col, v in values.items():
            df.loc[1, col] = v(df.loc[1]) if callable(v) else v
    return apply


# (rule named, corruption of row 1); a corruption breaks its rule and none listed before it
CORRUPTIONS = [
    ("unknown status", _set("status", lambda r: "converged-ish")),
    ("key fields missing", _set("ray", lambda r: -1)),
    ("r_lo is not a finite radius >= 0", _set("r_lo", lambda r: -r.r_lo)),
    ("r_lo > r_hi", _set("r_lo", lambda r: r.r_hi * 1.01)),
    ("r_ncr is not a radius >= 0", _set("r_ncr", lambda r: np.nan)),
    ("r_lo > r_ncr", _many(r_ncr=lambda r: r.r_lo * 0.9, r_hi=lambda r: r.r_lo * 1.05)),
    ("r_hi > r_ncr", _set("r_ncr", lambda r: (r.r_lo + r.r_hi) / 2)),
    ("bracket of an ok row is not closed", _set("r_lo", lambda r: r.r_hi * (1 - 3 * TOL))),
    ("capped row with a finite r_hi or r_ncr", _set("status", lambda r: CAPPED)),
    ("capped row below r_cap", _capped),
    ("a loop without a domain has r_lo > 0", _set("status", lambda r: NO_EQUILIBRIUM)),
    ("r_undecided is not NaN or a radius", _set("r_undecided", lambda r: -1.0)),
    ("r_bounded is not NaN or a radius", _set("r_bounded", lambda r: 0.0)),
    ("decided_by is not '<lower>/<upper>' of known verdicts", _set("decided_by", lambda r: "terminal_set")),
    ("an ok row's bracket is not certified at both ends", _set("decided_by", lambda r: "simulated/ncr_exit")),
    ("an orbit_heuristic row's upper end is not an orbit test", _set("status", lambda r: ORBIT_HEURISTIC)),
    ("counters out of range", _set("n_bisect", lambda r: r.n_sims + 1)),
    ("wall_s is not a finite time >= 0", _set("wall_s", lambda r: np.inf)),
    ("theta outside [0, 2 pi)", _set("theta", lambda r: 7.0)),
    ("d is not a unit vector", _many(**{f"d_{i}": (lambda r,
                                                   i=i: r[f"d_{i}"] * (1 + 1e-6)) for i in range(14)})),
    ("x is not r_lo d", _set("x_3", lambda r: r.x_3 * (1 + 1e-12) + 1e-300)),
    ("y is not C x", _set("y_1", lambda r: r.y_1 + 1e-6 * max(1.0, abs(r.y_1)))),
    ("yncr is not r_ncr C d", _set("yncr_0", lambda r: r.yncr_0 * (1 + 1e-6) + 1e-9)),
]


def test_a_real_estimate_passes_every_rule(real):
    df, C = real
    n, k, fixed = expected_columns(list(df.columns))
    assert (n, k, fixed) == (14, 2, list(FIXED))
    problems = row_problems(df, n, k, tol=TOL, r_cap=1e9, C=C)
    assert list(problems) == [""] * len(df)
    check_rows(df, "v.parquet", n, k, tol=TOL, C=C)  # raises nothing


@pytest.mark.parametrize("rule,corrupt", CORRUPTIONS, ids=[c[0] for c in CORRUPTIONS])
def test_each_rule_fails_on_its_corruption(real, rule, corrupt):
    df, C = real
    bad = df.copy()
    corrupt(bad)
    r_cap = 10 * float(df.r_lo.max()) if rule == "capped row below r_cap" else None
    problems = row_problems(bad, 14, 2, tol=TOL, r_cap=r_cap, C=C)
    assert problems[1] == rule
    assert list(problems.drop(index=1)) == [""] * (len(df) - 1)  # the other rows are untouched
    with pytest.raises(ResultsError, match=r"^v\.parquet: row 1 is inconsistent: .* \(1 bad rows in all\)$"):
        check_rows(bad, "v.parquet", 14, 2, tol=TOL, r_cap=r_cap, C=C)


def test_every_rule_has_a_corruption(real):
    """The list above covers each rule ``row_problems`` knows (a rule added later needs its corruption)."""
    import inspect

    from doa.results import verify

    source = inspect.getsource(verify.row_problems)
    rules = {name for (name, _) in CORRUPTIONS}
    named = {line.strip().split('("', 1)[1].split('"', 1)[0] for line in source.splitlines()
             if line.strip().startswith('("')}
    assert named == rules


def test_older_files_have_their_own_fixed_columns(real):
    df, _ = real
    body = [c for c in df.columns if c not in FIXED]
    assert expected_columns(list(PRE_DECIDED_FIXED) + body)[2] == list(PRE_DECIDED_FIXED)
    assert expected_columns(list(LEGACY_FIXED) + body)[2] == list(LEGACY_FIXED)
    swapped = list(df.columns)
    swapped[5], swapped[6] = swapped[6], swapped[5]  # r_lo and r_hi exchanged
    with pytest.raises(ResultsError, match=r"first difference at 'r_hi'"):
        expected_columns(swapped)
    # a sweep's parameters follow the belief columns
    assert expected_columns(list(df.columns) + ["N"], extra=["N"])[:2] == (14, 2)
    with pytest.raises(ResultsError, match="first difference at 'N'"):
        expected_columns(list(df.columns) + ["N"])
