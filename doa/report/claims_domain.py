"""The paper's general claims (abstract, §1, §3.3, §5) and its domain-of-attraction claims (§4.3).

General claims compare the three schemes of Example 1 (and the two allocators of Example 2): the verdict at
the paper's point, and again at x0 ×½ and ×2 (fragile when they differ); the margin lists, per condition,
which scheme keeps stability over the widest range (the margin rows).  Domain claims compare FCA-MPC with
standard MPC on mimo2x5 (slice and projection, the matched weight) and on ADMIRE (the x0 scale per fixed
condition along x0 and other directions); their margin is the range of horizons, stuck positions and weights
over which the verdict holds (the sweeps), fragile when it flips for N within a factor 2 of the paper's
N = 10 or for the stuck position within a factor 2 of the paper's.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from doa.report.claims import Claim, Evidence, Margins, any_fragile, at_scales, factor2, fmt, row
from doa.report.claims_examples import NO_GAP, SEGS, _cost

SIGNIFICANT = 0.10  # "significantly degraded": J_s more than 10 % above the better constrained scheme
LABEL = {
    "standard": "standard",
    "fca": "FCA",
    "qp": "QP",
    "unconstrained": "QP",
    "dfca-eq33": "dFCA",
    "dqp-eq33": "dQP",
}


def _degraded(t: dict) -> bool:
    """Tell whether Example 1 at one x0 scale is degraded (QP unstable alone, or its J_s 10 % worse)."""
    for _, k in SEGS:
        q, f, s = (row(t[k], m) for m in ("qp", "fca", "standard"))
        if q.stability == "unstable" and "unstable" not in (f.stability, s.stability):
            return True
        if _cost(q) > (1 + SIGNIFICANT) * min(_cost(f), _cost(s)):
            return True
    return False


def improves_verdict(example1: str, example2_ratio: float) -> str:
    """Return C2's verdict: Example 1's (over its segments) joined with Example 2's J_s ratio < 1."""
    both = {example1, "yes" if example2_ratio < 1 else "no"}
    return next(iter(both)) if len(both) == 1 else "partly"


def _widest(mg: Margins, scan: str, methods, condition=None) -> str:
    """``scan: FCA ≤ 1.08, standard ≤ 1.28, QP ≤ 1.32`` (each method's holding range)."""
    parts = []
    for m in methods:
        r = mg.get(scan, m, condition=condition)
        if r is None:
            continue
        if r.status == "fails_everywhere":
            parts.append(f"{LABEL.get(m, m)} nowhere (≥ {fmt(r.lo, 3)})")
        elif np.isfinite(r.threshold):
            parts.append(f"{LABEL.get(m, m)} {'≤' if r.seek == 'largest' else '≥'} {fmt(r.threshold, 3)}")
    return ", ".join(parts)


def general_claims(ev: Evidence) -> list[Claim]:
    """Abstract, §1, §5 (and the summary of §4.1)."""
    mg = Margins(ev.margins)
    deg = {s: "yes" if _degraded(t) else "no" for s, t in ev.ex1.items()}
    e2 = ev.ex2[ev.point_period]
    e2r = {k: e2[e2.key == k].iloc[0] for k in e2.key}
    e2_deg = _cost(e2r["dqp-eq32"]) > (1 + SIGNIFICANT) * _cost(e2r["dfca-eq32"])
    v = deg[1.0]
    verdict = "yes" if v == "yes" and e2_deg else ("partly" if (v == "yes") != e2_deg else "no")
    three = ("fca", "standard", "qp")
    where_worse = (
        f"x0 scale, tighter segment: {_widest(mg, 'x0-scale-per-segment', three)}; elevon stuck at −30° "
        f"(fixed): {_widest(mg, 'x0-scale-stuck-limit', ('fca', 'standard', 'unconstrained'))}; eq. 33 "
        f"period: {_widest(mg, 'ref-period', ('dfca-eq33', 'dqp-eq33'))}"
    )
    out = [
        Claim(
            "abstract, §1",
            "Neglecting the actuator constraints in the main controller (unconstrained MPC + "
            f"QP) degrades closed-loop performance and stability significantly (J_s > {SIGNIFICANT:.0%} "
            "worse, or unstable where a constrained scheme is stable)",
            verdict,
            f"Example 1 {'degraded' if v == 'yes' else 'not degraded'} at the point; Example 2 (eq. 32) J_s "
            f"QP / FCA {fmt(_cost(e2r['dqp-eq32']) / _cost(e2r['dfca-eq32']), 3)}",
            f"Example 1: {at_scales(deg)}; stability ranges — {where_worse}",
            factor2(deg),
        )
    ]
    imp = {}
    for s, t in ev.ex1.items():
        better = [_cost(row(t[k], "fca")) < _cost(row(t[k], "qp")) for _, k in SEGS]
        imp[s] = "yes" if all(better) else ("partly" if any(better) else "no")
    ex2_ratio = _cost(e2r["dfca-eq32"]) / _cost(e2r["dqp-eq32"])
    out.append(
        Claim(
            "abstract",
            "The feasibility notion (FCA-MPC) improves closed-loop performance over the "
            "modular scheme (unconstrained MPC + QP allocation)",
            improves_verdict(imp[1.0], ex2_ratio),
            "J_s FCA / QP: "
            + ", ".join(
                f"{n} {fmt(_cost(row(ev.ex1[1.0][k], 'fca')) / _cost(row(ev.ex1[1.0][k], 'qp')), 3)}"
                for n, k in SEGS
            )
            + f"; Example 2 (eq. 32): {fmt(ex2_ratio, 3)}",
            f"Example 1: {at_scales(imp)}",
            factor2(imp),
        )
    )
    rows = [mg.get("x0-scale-per-segment", "fca"), mg.get("tighter-fraction", "fca")]
    st = [row(ev.ex1[1.0][k], "fca").stability for _, k in SEGS]
    out.append(
        Claim(
            "§1, §4.1, §5",
            "FCA-MPC maintains closed-loop stability under severe conditions (faults)",
            "yes" if all(s == "stable" for s in st) else "no",
            ", ".join(f"{n}: {s}" for (n, _), s in zip(SEGS, st, strict=True)),
            f"tighter segment: {_widest(mg, 'x0-scale-per-segment', three)}; tightened limits: "
            f"{_widest(mg, 'tighter-fraction', three)}; stuck at −30°: "
            f"{_widest(mg, 'x0-scale-stuck-limit', ('fca', 'standard', 'unconstrained'))}; eq. 33 period: "
            f"{_widest(mg, 'ref-period', ('dfca-eq33', 'dqp-eq33'))}",
            any_fragile(rows),
            "FCA-MPC's range is the narrowest of the three in the tighter range, wider than QP's with the "
            "elevon at its limit and under eq. 33",
        )
    )
    gaps = [float(row(t[k], "fca").max_v_discrepancy) for t in ev.ex1.values() for _, k in SEGS]
    gaps += [
        float(tab[tab.key == k].max_v_discrepancy.iloc[0])
        for tab in ev.ex2.values()
        for k in ("dfca-eq32", "dfca-eq33")
    ]
    worst = max(gaps)
    out.append(
        Claim(
            "§1, §3.1",
            "FCA guarantees actuator commands inside the limits that produce the desired "
            "virtual control (v = v_d)",
            "yes" if worst < NO_GAP else "no",
            f"max ‖v_d − Bu‖∞ over every FCA run: {fmt(worst)}",
            f"every run measured (Example 1 at x0 ×½, ×1, ×2; Example 2 at periods "
            f"{', '.join(fmt(p, 3) for p in sorted(ev.ex2))} s): v_d ∈ P by construction",
            False,
        )
    )
    return out


def _sweep_ratio(ev: Evidence, key: str, col: str, param: str) -> pd.DataFrame:
    tab = ev.sweeps.get(key)
    if tab is None or col not in tab:
        return pd.DataFrame(columns=[param, "fault", col])
    fca = tab[tab.controller == "fca"]
    return fca[[param, "fault", col]].astype({col: float})


def _ratios(df: pd.DataFrame | None, hull: bool, support: pd.DataFrame | None = None) -> dict:
    """FCA / standard (and FCA R_v matched / standard) area per fault of a slice or projection estimate.

    A projection with its support-search table uses the true projection's inner areas (``projection_area``),
    without it the hull of the sampled boundary points.
    """
    if df is None or not len(df):
        return {}
    from doa.results.projection import projection_areas, slice_areas

    if hull and support is not None and len(support):
        from doa.results.metrics import plane_outputs
        from doa.results.support import projection_summary

        tab, col = projection_summary(support, df, plane_outputs(df)), "projection_area"
    else:
        tab = projection_areas(df) if hull else slice_areas(df)
        col = "hull_area" if hull else "area_uncapped"
    out = {}
    for fault, g in tab.groupby("fault", sort=False):
        a = g.set_index("controller")[col]
        if "standard" in a:
            out[fault] = {c: float(a[c] / a["standard"]) for c in ("fca", "fca-lq") if c in a}
            if "projection_unconverged" in g:  # an unsettled search's inner areas decide no verdict
                out[fault]["unsettled"] = bool((g.projection_unconverged > 0).any())
    return out


def domain_claims(ev: Evidence) -> list[Claim]:
    """§3.3, §4.3 and the abstract's domain statement."""
    sl, pr = _ratios(ev.slice, False), _ratios(ev.projection, True, getattr(ev, "support", None))
    pname = "projection (support search, inner areas)" if getattr(ev, "support", None) is not None else \
        "hull of sampled points"
    hor = _sweep_ratio(ev, "horizon-sweep", "area_fca_over_standard", "N")
    stk = _sweep_ratio(ev, "stuck-sweep", "fca_over_standard", "stuck_position")
    at_point = [v["fca"] > 1 for d in (sl, pr) for v in d.values() if "fca" in v and not v.get("unsettled")]
    verdict = "yes" if at_point and all(at_point) else ("partly" if any(at_point) else "no")
    near = hor[(hor.N >= 5) & (hor.N <= 20)]
    flips = bool(len(near)) and (near.area_fca_over_standard > 1).any() != (verdict != "no")
    # the stuck position within a factor 2 of the plant's +0.5, judged per ray (the volume ratio of 64 rays in
    # 14-D is dominated by one ray): FCA larger on most rays
    wins = _sweep_ratio(ev, "stuck-sweep", "frac_fca_gt_standard", "stuck_position")
    spos = wins[(wins.stuck_position >= 0.25) & (wins.stuck_position <= 1.0)]
    flips = flips or (bool(len(spos)) and (spos.frac_fca_gt_standard > 0.5).any() != (verdict != "no"))
    win = ev.sweeps.get("horizon-sweep")
    best = "–"
    if win is not None and "frac_fca_gt_standard" in win:
        w = win[win.controller == "fca"]
        i = w.frac_fca_gt_standard.astype(float).idxmax()
        best = f"{100 * float(w.frac_fca_gt_standard[i]):.3g} % of the rays (N = {w.N[i]}, {w.fault[i]})"
    lq = {f: v["fca-lq"] for d in (sl,) for f, v in d.items() if "fca-lq" in v}
    lqp = {f: v["fca-lq"] for f, v in pr.items() if "fca-lq" in v}
    margin = (
        f"slice, N = 3…20 (horizon sweep): {fmt(hor.area_fca_over_standard.min(), 3)} … "
        f"{fmt(hor.area_fca_over_standard.max(), 3)}; stuck position −1…1 (volume, 64 sphere rays): "
        f"{fmt(stk.fca_over_standard.min(), 3)} … {fmt(stk.fca_over_standard.max(), 3)}; matched R_v = "
        f"(B R_u⁻¹ Bᵀ)⁻¹: slice {', '.join(f'{f} {fmt(v, 3)}' for f, v in lq.items()) or '–'}, projection "
        f"{', '.join(f'{f} {fmt(v, 3)}' for f, v in lqp.items()) or '–'}; FCA's radius is larger on at "
        f"most {best}"
    )
    out = [
        Claim(
            "abstract, §1, §3.3, §4.3 (Figs. 10-12), §5",
            "FCA-MPC (substantially) enlarges the domain of attraction compared with standard MPC",
            verdict,
            "area FCA / standard — slice (rays capped for nobody): "
            + ", ".join(f"{f} {fmt(v['fca'], 3)}" for f, v in sl.items())
            + f"; {pname}: "
            + ", ".join(f"{f} {fmt(v['fca'], 3)}"
                        + (" (search unsettled: no verdict)" if v.get("unsettled") else "")
                        for f, v in pr.items()),
            margin,
            flips,
            enlarged_where(hor, _with_interval(ev, stk), verdict),
        )
    ]
    out.append(_several_systems(ev))
    out.append(_lower_dimension(ev))
    out.append(_faults_reduce(ev))
    return out


def _with_interval(ev: Evidence, stk: pd.DataFrame) -> pd.DataFrame:
    """Return the stuck sweep's volume ratios with their lower 95 % bound when the summary has it."""
    lo = _sweep_ratio(ev, "stuck-sweep", "fca_over_standard_lo", "stuck_position")
    return stk.join(lo[["fca_over_standard_lo"]]) if len(lo) else stk


def enlarged_where(hor: pd.DataFrame, stk: pd.DataFrame, verdict: str) -> str:
    """Describe the settings beyond the point where FCA-MPC's domain is the larger, from the sweeps' ratios.

    ``hor``: the horizon sweep's slice-area ratios (``N``, ``fault``, ``area_fca_over_standard``); ``stk``:
    the stuck sweep's volume ratios (``stuck_position``, ``fca_over_standard`` and, when present, its interval
    ``fca_over_standard_lo``).  The sentence states the verdict at the point and every setting against it.
    """
    at = {"yes": "larger", "partly": "larger in part", "no": "not larger"}.get(verdict, verdict)
    parts = []
    if len(hor):
        big = hor[hor.area_fca_over_standard.astype(float) > 1]
        parts.append(f"slice area larger at {len(big)} of {len(hor)} horizon-sweep settings"
                     + (f" (up to {fmt(big.area_fca_over_standard.max(), 3)})" if len(big) else ""))
    if len(stk):
        q = stk.fca_over_standard.astype(float)
        big = stk[q > 1]
        sure = (f"; {int((stk.fca_over_standard_lo.astype(float) > 1).sum())} with the interval above 1"
                if "fca_over_standard_lo" in stk else "")
        parts.append(f"volume larger at {len(big)} of {len(stk)} stuck positions"
                     + (f" (up to {fmt(q.max(), 3)} at {fmt(stk.stuck_position[q.idxmax()], 3)}{sure})"
                        if len(big) else ""))
    if not parts:
        return f"FCA's domain {at} at the point; no sweep measured"
    return f"FCA's domain {at} at the point; " + "; ".join(parts)


def lower_dimension_verdict(vol_ratios, ncr_shares, win_fracs) -> tuple[str, str, str]:
    """``(verdict, measured, margin)`` of §3.3's reason from the numbers it cites.

    ``vol_ratios``: vol(P)/vol(AMS) per plant and fault; ``ncr_shares``: per estimate, the share of rays where
    FCA-MPC's NCR bound is at most standard MPC's; ``win_fracs``: per estimate or sweep, the share of rays
    where FCA-MPC's radius is the larger.  The v-space restriction is the reason of an enlargement only if it
    enlarged something: ``no`` when P ⊆ AMS held everywhere and FCA's NCR bound was nowhere larger (then it
    can only shrink the null-controllable region; it bounds that region, not the domain, so FCA's domain can
    still be larger on some rays, for another reason); ``partly`` when FCA's NCR bound is the larger on some
    rays or a volume ratio exceeds 1 (the restriction enlarged a bound somewhere).
    """
    r = pd.Series(vol_ratios, dtype=float).dropna()
    sh = [float(x) for x in ncr_shares]
    wf = [float(x) for x in win_fracs if np.isfinite(x)]
    shrinks = bool(len(r)) and bool((r <= 1 + 1e-9).all()) and bool(sh) and all(x >= 1 - 1e-12 for x in sh)
    verdict = "no" if shrinks else ("partly" if len(r) or sh else "no")
    measured = (f"vol(P)/vol(AMS) {fmt(r.min(), 3)} … {fmt(r.max(), 3)}; rays where FCA's NCR bound ≤ "
                f"standard's: {', '.join(f'{100 * x:.0f} %' for x in sh) or '–'}")
    wins = (f"FCA's radius is nevertheless larger on up to {100 * max(wf):.3g} % of the rays"
            if wf and max(wf) > 0 else "FCA's radius is larger on no ray measured")
    if shrinks:
        margin = ("P ⊆ AMS on every plant and fault measured, and FCA's NCR bound nowhere above standard's: "
                  "the v-space restriction shrinks the null-controllable region (it bounds that region, not "
                  f"the domain); {wins}")
    else:
        margin = f"FCA's NCR bound or vol(P)/vol(AMS) exceeds standard's somewhere measured; {wins}"
    return verdict, measured, margin


def _several_systems(ev: Evidence) -> Claim:
    """§3.3: 'the comparison is done for several systems': ADMIRE's x0 scale per fixed condition."""
    mg = Margins(ev.margins)
    conds = list(dict.fromkeys(mg.main[mg.main.margin == "x0-scale"].condition))
    larger, frac = [], []
    for c in conds:
        f, s = mg.get("x0-scale", "fca", condition=c), mg.get("x0-scale", "standard", condition=c)
        if f is None or s is None or not (np.isfinite(f.threshold) and np.isfinite(s.threshold)):
            continue
        larger.append((c, bool(f.lo > s.hi), f.threshold / s.threshold))
        df_, ds = mg.directions(c, "fca"), mg.directions(c, "standard")
        ok = np.isfinite(df_) & np.isfinite(ds)
        if ok.any():
            frac.append((c, float(np.mean(df_[ok] > ds[ok] * 1.01)), int(ok.sum())))
    wins = [c for c, w, _ in larger if w]
    verdict = "no" if not wins else ("yes" if len(wins) == len(larger) else "partly")
    return Claim(
        "§3.3",
        "The enlargement is observed for several systems (here also ADMIRE: the largest stable "
        "x0 scale, fixed faults, certified)",
        verdict,
        "FCA / standard along x0: " + ", ".join(f"{c} {fmt(q, 3)}" for c, _, q in larger),
        "FCA larger beyond the brackets in "
        + (", ".join(wins) or "no condition")
        + "; other directions where FCA's scale exceeds standard's by 1 %: "
        + ", ".join(f"{c} {k * 100:.0f} % of {n}" for c, k, n in frac),
        None,
        "the unconstrained (QP) scheme's scale is within a few per cent of standard MPC's",
    )


def _lower_dimension(ev: Evidence) -> Claim:
    """§3.3's reason: a lower-dimensional problem cannot enlarge the domain beyond the attainable set's."""
    vol = ev.volumes
    ratios = vol.ratio.dropna() if vol is not None else pd.Series(dtype=float)
    share, wins = [], []
    for df in (ev.slice, ev.projection):
        if df is None:
            continue
        both = df[df.controller.isin(["fca", "standard"])]
        w = both.pivot_table(index=["fault", "ray"], columns="controller", values="r_ncr")
        w = w.replace(np.inf, np.nan).dropna()
        if len(w):
            share.append(float((w.fca <= w.standard * (1 + 1e-9)).mean()))
        r = both.pivot_table(index=["fault", "ray"], columns="controller", values="r_lo").dropna()
        if {"fca", "standard"} <= set(r.columns) and len(r):
            wins.append(float((r.fca > r.standard * 1.001).mean()))
    for tab in ev.sweeps.values():
        if "frac_fca_gt_standard" in tab:
            wins += list(tab.frac_fca_gt_standard.dropna().astype(float))
    verdict, measured, margin = lower_dimension_verdict(ratios, share, wins)
    return Claim(
        "§3.3",
        "The enlargement is due to solving the problem in the lower-dimensional v space with the "
        "static relation v = Bu",
        verdict,
        measured,
        margin,
        False,
    )


def _faults_reduce(ev: Evidence) -> Claim:
    """§4.3: actuator faults reduce the domain of attraction."""
    from doa.results.projection import slice_areas

    red = {}
    if ev.slice is not None and len(ev.slice):
        tab = slice_areas(ev.slice[ev.slice.controller.isin(["fca", "standard"])])
        for c, g in tab.groupby("controller"):
            a = g.set_index("fault").area_uncapped
            red[c] = {f: float(a[f] / a["none"]) for f in ("tighter", "stuck") if f in a and "none" in a}
    mg = Margins(ev.margins)
    adm = []
    for m in ("fca", "standard"):
        base = mg.get("x0-scale", m, condition="fault-free")
        rows = mg.main[
            (mg.main.margin == "x0-scale") & (mg.main.method == m) & (mg.main.condition != "fault-free")
        ]
        if base is not None and len(rows):
            smaller = [
                c
                for c, t in zip(rows.condition, rows.threshold, strict=True)
                if np.isfinite(t) and t < base.threshold
            ]
            adm.append(f"{LABEL[m]} {len(smaller)}/{int(np.isfinite(rows.threshold).sum())}")
    ok = bool(red) and all(v < 1 for d in red.values() for v in d.values())
    return Claim(
        "§4.3",
        "Actuator faults reduce the domain of attraction",
        "yes" if ok else "no",
        "; ".join(f"{c}: " + ", ".join(f"{f}/none {fmt(v, 3)}" for f, v in d.items()) for c, d in red.items())
        + " (slice areas, rays capped for nobody)",
        "ADMIRE, fixed conditions whose x0 scale is below the fault-free one: "
        + (", ".join(adm) or "–")
        + "; mimo2x5 tighter: exactly ¼ (homogeneity)",
        False,
    )
