"""The claims of the paper's §4.1 (Example 1, ADMIRE) and §4.2 (Example 2, planar robot), with margins.

Each verdict is taken at the paper's point (the report's scenario as run) and, where the claim is a
comparison of costs or signals, also at the factor-2 neighbours of the scenario's scalar (x0 ×½ and ×2 for
Example 1, the reference period ×½ and ×2 for Example 2): the margin is the list of those verdicts, and the
claim is fragile when they differ.  Where the claim is about stability, the margin is the holding range of
the method's margin rows (:mod:`doa.margin.job`: the largest x0 scale, the smallest tightened-limit fraction,
the stuck positions and stick times that keep the segment stable, the reference periods and radii that are
tracked) and fragile is the rows' own flag.
"""

from __future__ import annotations

import math

import numpy as np

from doa.report.claims import (
    Claim,
    Evidence,
    Margins,
    any_fragile,
    at_scales,
    factor2,
    fmt,
    interval_text,
    range_text,
    row,
)

SEGS = (("fault-free", "1"), ("tighter", "2"), ("stuck", "3"))
SLIGHT = 1.5  # "slight degradation": a J_s ratio below this (the paper gives no number)
NO_GAP = 1e-6  # "no mismatch": ‖v_d − Bu‖∞ below the QP tolerance (a discrepancy is above it)


def _cost(r) -> float:
    """J_s of a segment row; an unstable (diverged) run costs infinity, a run not reached NaN."""
    if r.stability == "unstable" or str(r.stability).startswith("failed"):
        return math.inf
    return float(r.J_s) if not math.isnan(float(r.J_s)) else math.inf


def _stability_margin(mg: Margins, method: str) -> tuple[str, list]:
    """Return the holding ranges of one method over the Example 1 scenario scans."""
    items = [
        ("tighter segment", mg.get("x0-scale-per-segment", method)),
        ("fault-free segment", mg.get("x0-scale-fault-free-segment", method)),
        ("tighter limits", mg.get("tighter-fraction", method)),
        ("stick time", mg.get("stick-time", method)),
    ]
    pos = (
        mg.get("stuck5-position", method, seek="largest"),
        mg.get("stuck5-position", method, seek="smallest"),
    )
    text = "; ".join(f"{k}: {range_text(r)}" for k, r in items if r is not None)
    if any(r is not None for r in pos):
        text += f"; stuck from 50 s: {interval_text(pos)}"
    return text or "not measured", [r for _, r in items] + list(pos)


def example1_claims(ev: Evidence) -> list[Claim]:
    """§4.1: Figs. 2-4 and Tables 1-3."""
    mg = Margins(ev.margins)
    t = ev.ex1[1.0]
    out = []
    for key, where, who in (
        ("standard", "§4.1, Fig. 2", "MPC without control allocation (standard MPC)"),
        ("fca", "§4.1, Fig. 3", "FCA-MPC"),
    ):
        st = {n: row(t[k], key).stability for n, k in SEGS}
        ok = all(v == "stable" for v in st.values())
        text, rows = _stability_margin(mg, key)
        out.append(
            Claim(
                where,
                f"{who} keeps stability in all three conditions",
                "yes" if ok else "no",
                ", ".join(f"{n}: {v}" for n, v in st.items()),
                text,
                any_fragile(rows),
            )
        )
    out += _cost_claims(ev)
    for seg, k, where in (("tighter", "2", "§4.1, Table 2"), ("stuck", "3", "§4.1, Fig. 4(a), Table 3")):
        s = row(t[k], "qp").stability
        if seg == "tighter":
            rows = [mg.get("x0-scale-per-segment", "qp"), mg.get("tighter-fraction", "qp")]
            text = (
                f"QP stable for {range_text(rows[0])} (tighter segment) and {range_text(rows[1])}: the "
                "claim holds beyond"
            )
            note = ""
        else:
            pos = (
                mg.get("stuck5-position", "qp", seek="largest"),
                mg.get("stuck5-position", "qp", seek="smallest"),
            )
            stick = mg.get("stick-time", "qp")
            fixed = mg.get("x0-scale-uncertified", "unconstrained", condition="stuck -5°")
            limit = mg.get("x0-scale-stuck-limit", "unconstrained")
            rows = [stick, *pos]
            text = (
                f"QP stable for {range_text(stick)}, stuck from 50 s at {interval_text(pos)}; fixed −5° "
                f"fault: {range_text(fixed)}; elevon stuck at its −30° limit: QP stable "
                f"{range_text(limit)} (there the claim holds)"
            )
            sens = (
                f"; stuck at −5° (`example1-admire-stuck5`): {row(ev.stuck5, 'qp').stability}"
                if ev.stuck5 is not None
                else ""
            )
            s += sens
            note = (
                "the actuator sticks where it is at t = 50 s (≈ 0 after the reset's transient): three "
                "healthy actuators still produce the small v asked for"
            )
        out.append(
            Claim(
                where,
                f"Unconstrained MPC + QP is unstable in the {seg} condition",
                "yes" if s.startswith("unstable") else "no",
                f"{seg}: {s}",
                text,
                any_fragile(rows),
                note,
            )
        )
    verdicts, gaps = {}, {}
    for sc, tabs in ev.ex1.items():
        dq = max(float(row(tabs[k], "qp").max_v_discrepancy) for _, k in SEGS)
        df_ = max(float(row(tabs[k], "fca").max_v_discrepancy) for _, k in SEGS)
        verdicts[sc] = "yes" if dq > NO_GAP and df_ < NO_GAP else "no"
        gaps[sc] = (dq, df_)
    out.append(
        Claim(
            "§4.1, Fig. 4(b)",
            "Unconstrained MPC + QP shows a discrepancy between desired and produced v; FCA-MPC none",
            verdicts[1.0],
            f"max ‖v_d − Bu‖∞: QP {fmt(gaps[1.0][0])}, FCA {fmt(gaps[1.0][1])}",
            at_scales(verdicts) + "; FCA's v_d lies in P by construction",
            factor2(verdicts),
        )
    )
    return out


def _cost_claims(ev: Evidence) -> list[Claim]:
    """Judge the J_s and timing claims of Tables 1-3, judged at x0 ×½, ×1, ×2."""
    worse, same, tight, fast = {}, {}, {}, {}
    meas = {}
    for sc, t in ev.ex1.items():
        r = {(n, key): row(t[k], key) for n, k in SEGS for key in ("standard", "fca", "qp")}
        ratio = [_cost(r[(n, "fca")]) / _cost(r[(n, "standard")]) for n, _ in SEGS]
        worse[sc] = (
            "yes" if all(q >= 1 for q in ratio) else ("partly" if any(q >= 1 for q in ratio) else "no")
        )
        js = [_cost(r[("fault-free", k)]) for k in ("standard", "fca", "qp")]
        spread = max(js) / min(js) - 1
        same[sc] = "yes" if spread < 0.05 else "no"
        inc = [_cost(r[("tighter", k)]) > _cost(r[("fault-free", k)]) for k in ("standard", "fca")]
        tight[sc] = "yes" if all(inc) else "no"
        us = [float(r[(n, "fca")].median_us) < float(r[(n, "standard")].median_us) for n, _ in SEGS]
        fast[sc] = "yes" if all(us) else ("partly" if any(us) else "no")
        meas[sc] = (ratio, js, spread, r)
    ratio, js, spread, r = meas[1.0]
    spreads = ", ".join(f"×{fmt(s, 3)}: {100 * meas[s][2]:.1f} %" for s in sorted(meas))
    return [
        Claim(
            "§4.1, Tables 1-3",
            "FCA-MPC has a slightly worse cost than standard MPC (J_s FCA ≥ standard)",
            worse[1.0],
            "J_s FCA / standard: "
            + ", ".join(f"{n} {fmt(q, 3)}" for (n, _), q in zip(SEGS, ratio, strict=True)),
            at_scales(worse),
            factor2(worse),
            "an unstable segment costs ∞",
        ),
        Claim(
            "§4.1, Table 1",
            "In fault-free operation all strategies have the same performance (paper: "
            "5.61-5.71, spread 1.8 %; ours: spread < 5 %)",
            same[1.0],
            f"J_s {', '.join(fmt(j) for j in js)}: spread {100 * spread:.1f} %",
            at_scales(same) + f" (spread {spreads})",
            factor2(same),
            "x0 saturates the actuators at t = 0; R_u = I against R_v = I weigh different things",
        ),
        Claim(
            "§4.1, Tables 1-2",
            "Tightening the range increases J_s (standard and FCA)",
            tight[1.0],
            ", ".join(
                f"{k}: {fmt(_cost(r[('tighter', k)]) / _cost(r[('fault-free', k)]), 3)}×"
                for k in ("standard", "fca")
            ),
            at_scales(tight),
            factor2(tight),
        ),
        Claim(
            "§4.1, Tables 1-3",
            "FCA-MPC needs less computation time than standard MPC",
            fast[1.0],
            ", ".join(
                f"{n}: {fmt(float(r[(n, 'fca')].median_us), 3)} vs "
                f"{fmt(float(r[(n, 'standard')].median_us), 3)} µs"
                for n, _ in SEGS
            ),
            at_scales(fast),
            factor2(fast),
            "medians of the controller step on this machine; both steps are dominated by the same Python "
            "overhead, not by the QP dimension (N·d vs N·m variables)",
        ),
    ]


def example2_claims(ev: Evidence) -> list[Claim]:
    """§4.2: Figs. 6-9."""
    mg = Margins(ev.margins)
    p0 = ev.point_period
    t = {p: {k: tab[tab.key == k].iloc[0] for k in tab.key} for p, tab in ev.ex2.items()}
    r = t[p0]
    per = {k: mg.get("ref-period", k) for k in ("dqp-eq32", "dfca-eq32", "dfca-eq33", "dqp-eq33")}
    rad = {k: mg.get("ref-radius", k) for k in per}

    def track(k):
        return f"{range_text(per[k])}, {range_text(rad[k])}"

    def by_period(fn):
        return {p: fn(tp) for p, tp in t.items()}

    gap = by_period(lambda tp: "yes" if float(tp["dqp-eq32"].max_v_discrepancy) > NO_GAP else "no")
    nogap = by_period(
        lambda tp: (
            "yes"
            if max(float(tp[k].max_v_discrepancy) for k in ("dfca-eq32", "dfca-eq33")) < NO_GAP
            else "no"
        )
    )
    better = by_period(lambda tp: "yes" if _cost(tp["dfca-eq32"]) < _cost(tp["dqp-eq32"]) else "no")
    slight = by_period(lambda tp: "yes" if _cost(tp["dfca-eq33"]) < SLIGHT * _cost(tp["dfca-eq32"]) else "no")
    held = r["dqp-eq32"].stability in ("stable", "bounded")
    out = [
        Claim(
            "§4.2, Fig. 6(a)",
            "Unconstrained MPC + dynamic QP (eq. 32): output tracking is done",
            "yes" if held else "no",
            f"{r['dqp-eq32'].stability}",
            f"tracks for {track('dqp-eq32')}",
            any_fragile([per["dqp-eq32"], rad["dqp-eq32"]]),
        ),
        Claim(
            "§4.2, Fig. 6(b)",
            "Dynamic QP allocation: discrepancy between desired and actual v (eq. 32)",
            gap[p0],
            f"max ‖v_d − Bu‖∞ = {fmt(float(r['dqp-eq32'].max_v_discrepancy))}",
            at_scales(gap, "period ", " s"),
            factor2(gap),
        ),
        Claim(
            "§4.2, Fig. 7(b)",
            "Dynamic FCA: no mismatch between desired and actual v",
            nogap[p0],
            f"max ‖v_d − Bu‖∞ = {fmt(float(r['dfca-eq32'].max_v_discrepancy))} (eq. 32), "
            f"{fmt(float(r['dfca-eq33'].max_v_discrepancy))} (eq. 33)",
            at_scales(nogap, "period ", " s"),
            factor2(nogap),
        ),
        Claim(
            "§4.2, Fig. 7(a)",
            "Dynamic FCA improves the transient response over dynamic QP (eq. 32)",
            better[p0],
            f"J_s {fmt(float(r['dfca-eq32'].J_s))} (FCA) vs {fmt(float(r['dqp-eq32'].J_s))} (QP)",
            at_scales(better, "period ", " s"),
            factor2(better),
        ),
    ]
    s = r["dqp-eq33"].stability
    out.append(
        Claim(
            "§4.2",
            "With eq. 33, dynamic QP allocation leads to closed-loop instability",
            "yes" if s == "unstable" else "no",
            s,
            f"QP tracks for {track('dqp-eq33')}: the claim holds below that period, above that radius",
            any_fragile([per["dqp-eq33"], rad["dqp-eq33"]]),
        )
    )
    s = r["dfca-eq33"].stability
    out.append(
        Claim(
            "§4.2, Fig. 8",
            "With eq. 33, dynamic FCA-MPC maintains stability",
            "yes" if s != "unstable" else "no",
            s,
            f"FCA tracks for {track('dfca-eq33')}",
            any_fragile([per["dfca-eq33"], rad["dfca-eq33"]]),
            "the rate limits of eq. 33 (≤ 0.0005 N per sample) decide, for both allocators",
        )
    )
    out.append(
        Claim(
            "§4.2, Fig. 8",
            f"Dynamic FCA-MPC under eq. 33 degrades only slightly from eq. 32 "
            f"(J_s ratio < {SLIGHT:g}, our reading of 'slight')",
            slight[p0],
            f"J_s eq. 33 / eq. 32: {fmt(_cost(r['dfca-eq33']) / _cost(r['dfca-eq32']), 3)}",
            at_scales(slight, "period ", " s"),
            factor2(slight),
        )
    )
    out.append(_region_claim(ev))
    return out


def _region_claim(ev: Evidence) -> Claim:
    """Fig. 9: the dynamic feasible region changes from sample to sample (eq. 25)."""
    polys = ev.regions
    if len(polys) < 2:
        return Claim(
            "§4.2, Fig. 9",
            "The dynamic feasible region is time varying",
            "no",
            "fewer than two regions recorded",
            "not measured",
        )
    areas = []
    for _, V, _ in polys:
        x, y = V[:, 0], V[:, 1]
        areas.append(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
    change = max(abs(a / areas[0] - 1) for a in areas[1:])
    shift = max(float(np.abs(V.mean(axis=0) - polys[0][1].mean(axis=0)).max()) for _, V, _ in polys[1:])
    ok = change > 1e-6 or shift > 1e-9
    return Claim(
        "§4.2, Fig. 9",
        "The dynamic feasible region is time varying (eq. 25)",
        "yes" if ok else "no",
        f"samples {polys[0][0]}-{polys[-1][0]}: area changes by up to {100 * change:.3g} %, centroid "
        f"moves by up to {fmt(shift, 3)} N",
        "every sample where a rate limit is tighter than a position limit (eq. 9, 25: the region "
        "depends on u(t−1)); a structural property",
        None,
    )
