"""Report wording computed from the numbers it cites: synthetic numbers that flip each verdict."""

from __future__ import annotations

import pandas as pd

from doa.margin.estimate import decided
from doa.report.claims_domain import enlarged_where, improves_verdict, lower_dimension_verdict
from doa.report.domain import non_interval_headline


def test_the_v_space_reason_is_refuted_only_while_every_ncr_bound_shrinks():
    verdict, measured, margin = lower_dimension_verdict([0.56, 1.0], [1.0, 1.0], [0.03, 0.8])
    assert verdict == "no" and "0.56 … 1" in measured and "100 %, 100 %" in measured
    assert "bounds that region, not the domain" in margin and "larger on up to 80 % of the rays" in margin
    verdict, _, margin = lower_dimension_verdict([0.56, 1.0], [1.0, 0.97], [0.0])
    assert verdict == "partly" and "exceeds standard's somewhere" in margin  # an NCR bound larger: not "no"
    verdict, _, margin = lower_dimension_verdict([1.02], [1.0], [])
    assert verdict == "partly" and "larger on no ray measured" in margin
    assert lower_dimension_verdict([0.9], [1.0], [0.0])[2].endswith(
        "FCA's radius is larger on no ray measured")


def _stk(q, lo):
    return pd.DataFrame({"stuck_position": [-0.5, 0.0, 0.5], "fault": "stuck", "fca_over_standard": q,
                         "fca_over_standard_lo": lo})


def test_where_fca_is_larger_is_listed_beside_a_no_at_the_point():
    hor = pd.DataFrame({"N": [5, 10, 20], "fault": "stuck", "area_fca_over_standard": [0.6, 0.7, 0.8]})
    text = enlarged_where(hor, _stk([0.3, 0.9, 4.65], [0.1, 0.5, 1.2]), "no")
    assert text.startswith("FCA's domain not larger at the point")
    assert "slice area larger at 0 of 3 horizon-sweep settings" in text
    assert "volume larger at 1 of 3 stuck positions (up to 4.65 at 0.5; 1 with the interval above 1)" in text
    text = enlarged_where(hor.assign(area_fca_over_standard=[1.1, 0.7, 0.8]), _stk([0.3, 0.9, 0.95],
                                                                                   [0.1, 0.5, 0.6]), "yes")
    assert ("FCA's domain larger at the point" in text
            and "larger at 1 of 3 horizon-sweep settings (up to 1.1)" in text)
    assert "volume larger at 0 of 3 stuck positions" in text
    assert enlarged_where(hor.iloc[:0], _stk([1, 1, 1], [1, 1, 1]).iloc[:0], "no").endswith(
        "no sweep measured")


def test_the_validation_headline_names_the_worst_group():
    rows = [("none", "fca", True)] * 16 + [("stuck", "standard", i >= 9) for i in range(16)]
    scans = pd.DataFrame(rows, columns=["fault", "controller", "interval"])
    text = non_interval_headline(scans, "admire")
    assert "on admire: 28.1 % of 32" in text and "9 of 16 under `stuck`, `standard`" in text
    scans["interval"] = True
    scans.loc[20, "interval"] = False
    assert "1 of 16 under `stuck`, `standard`" in non_interval_headline(scans, "mimo2x5")


def test_a_margin_row_is_certified_only_from_an_ok_ray():
    assert decided("ok") == "certified"
    for status in ("orbit_heuristic", "ok_simulated", "capped", "no_certificate"):
        assert decided(status) == f"uncertified ({status})"
    assert decided("undecided").startswith("uncertified")


def _support(settled: bool):
    rows = []
    for ctl, h in (("fca", 2.0), ("standard", 1.0)):
        for k, (x, y) in enumerate(((h, h), (-h, h), (-h, -h), (h, -h))):
            rows.append({"fault": "stuck", "controller": ctl, "kind": "member", "angle": k,
                         "y_a": x, "y_b": y, "r_lo": 1.0, "decided_by": "terminal_set/ncr_bound", "n_sims": 1,
                         "best": True, "converged": settled})
    return pd.DataFrame(rows)


def test_an_unsettled_projection_ratio_decides_no_verdict():
    from doa.report.claims_domain import _ratios

    rays = pd.DataFrame({"fault": ["stuck"] * 2, "controller": ["fca", "standard"], "ray": [0, 0],
                         "decided_by": ["none/ncr_exit"] * 2, "r_lo": [0.0, 0.0], "status": ["undecided"] * 2,
                         "y_0": [0.0, 0.0], "y_1": [0.0, 0.0], "theta": [float("nan")] * 2})
    settled = _ratios(rays, True, _support(True))["stuck"]
    assert settled["fca"] == 4.0 and not settled["unsettled"]  # inner areas 16 / 4
    assert _ratios(rays, True, _support(False))["stuck"]["unsettled"]


def test_no_interval_no_interval_words():
    hor = pd.DataFrame({"N": [10], "fault": "stuck", "area_fca_over_standard": [0.6]})
    stk = _stk([0.3, 0.9, 4.65], [0.1, 0.5, 1.2]).drop(columns="fca_over_standard_lo")
    assert enlarged_where(hor, stk, "no").endswith("(up to 4.65 at 0.5)")


def test_c2_joins_example_1_and_example_2():
    """C2: 'no' on Example 1 beside Example 2's J_s ratio 0.716 is 'partly', never a plain 'no'."""
    assert improves_verdict("no", 0.716) == "partly"
    assert improves_verdict("no", 1.2) == "no"
    assert improves_verdict("yes", 0.9) == "yes"
    assert improves_verdict("yes", 1.0) == "partly"  # a ratio of 1 is no improvement
    assert improves_verdict("partly", 0.5) == "partly"

