"""The paper's §4 claims, each judged from the measured tables of the report (data in, verdicts out).

:func:`claims` takes the scenario tables of Examples 1 and 2 (:func:`doa.scenarios.scenario_tables`) and
the :func:`doa.metrics.summarize` table of the Figs. 10-12 estimate, and returns one :class:`Claim` per
statement of the paper with what was measured; :mod:`doa.report` prints them as its claims table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import pandas as pd

from .metrics import shoelace


def fmt(v, digits=4) -> str:
    """Format a measured number for a table: ``digits`` significant digits, NaN and None as a dash."""
    if isinstance(v, str):
        return v
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    return f"{v:.{digits}g}"


@dataclass
class Claim:
    """One claim of the paper's §4 and what we measured."""

    where: str
    claim: str
    reproduced: str  # "yes" | "no" | "partly"
    measured: str
    note: str = ""


def _row(tab: pd.DataFrame, key: str) -> pd.Series:
    return tab[tab.key == key].iloc[0]


def claims(tabs1: dict, tab2: pd.DataFrame, slow: pd.DataFrame, doa: pd.DataFrame,
           stuck5: pd.DataFrame | None = None, est: pd.DataFrame | None = None) -> list[Claim]:
    """Judge the paper's §4 claims from the measured tables (``stuck5``: Table 3 of the -5° run).

    ``doa`` is the :func:`doa.metrics.summarize` table of the Figs. 10-12 estimate ``est``.
    """
    return [*_example1_claims(tabs1, stuck5), *_example2_claims(tab2, slow), *_domain_claims(doa, est)]


def _example1_claims(tabs1: dict, stuck5: pd.DataFrame | None) -> list[Claim]:
    out = []
    t1, t2, t3 = tabs1["1"], tabs1["2"], tabs1["3"]
    segs = {"fault-free": t1, "tighter": t2, "stuck": t3}

    def st(key):
        return ", ".join(f"{n}: {_row(t, key).stability}" for n, t in segs.items())

    ok = all(_row(t, "standard").stability == "stable" for t in segs.values())
    out.append(Claim("§4.1, Fig. 2", "MPC without control allocation keeps stability in all three conditions",
                     "yes" if ok else "no", st("standard")))
    ok = all(_row(t, "fca").stability == "stable" for t in segs.values())
    out.append(Claim("§4.1, Fig. 3", "FCA-MPC keeps stability in all three conditions", "yes" if ok else "no",
                     st("fca")))
    worse = [float(_row(t, "fca").J_s) >= float(_row(t, "standard").J_s) for t in segs.values()]
    out.append(Claim("§4.1, Tables 1-3",
                     "FCA-MPC has a slightly worse cost than standard MPC (J_s FCA ≥ standard)",
                     "yes" if all(worse) else ("partly" if any(worse) else "no"),
                     ", ".join(f"{n}: {fmt(float(_row(t, 'fca').J_s) / float(_row(t, 'standard').J_s), 3)}×"
                               for n, t in segs.items()) + " (J_s FCA / standard)"))
    for n, t, where in (("tighter", t2, "Table 2"), ("stuck", t3, "§4.1, Fig. 4(a), Table 3")):
        s = _row(t, "qp").stability
        sens = (f"; stuck at −5° instead (`example1-admire-stuck5`): {_row(stuck5, 'qp').stability}"
                if n == "stuck" and stuck5 is not None else "")
        note = ("the actuator sticks at its position at t = 50 s, which is ≈ 0 after the transient of the "
                "30 s reset has decayed; with three healthy actuators for three virtual controls the QP "
                "allocator can still produce the small v the regulator asks for" if n == "stuck" else "")
        out.append(Claim(where, f"Unconstrained MPC + QP is unstable in the {n} condition"
                         + (" (loses stability after the actuator sticks)" if n == "stuck" else ""),
                         "yes" if s == "unstable" else "no", f"{n}: {s}" + sens, note))
    dq = max(float(_row(t, "qp").max_v_discrepancy) for t in segs.values())
    df_ = max(float(_row(t, "fca").max_v_discrepancy) for t in segs.values())
    out.append(Claim("§4.1, Fig. 4(b)",
                     "Unconstrained MPC + QP shows a discrepancy between desired and produced v; "
                     "FCA-MPC none", "yes" if dq > 1e-6 and df_ < 1e-9 else "no",
                     f"max ‖v_d − Bu‖∞: QP {fmt(dq)}, FCA {fmt(df_)}"))
    js = [float(_row(t1, k).J_s) for k in ("standard", "fca", "qp")]
    spread = max(js) / min(js) - 1
    out.append(Claim("§4.1", "In fault-free operation all strategies have the same performance "
                     "(paper: 5.61-5.71, spread 1.8%)", "yes" if spread < 0.05 else "no",
                     f"J_s {', '.join(fmt(j) for j in js)}: spread {100 * spread:.1f}%"))
    inc = [float(_row(t2, k).J_s) > float(_row(t1, k).J_s) for k in ("standard", "fca")]
    out.append(Claim("§4.1", "Tightening the range increases J_s (standard and FCA)",
                     "yes" if all(inc) else "no",
                     ", ".join(f"{k}: {fmt(float(_row(t2, k).J_s) / float(_row(t1, k).J_s), 3)}×"
                               for k in ("standard", "fca"))))
    faster = [float(_row(t, "fca").median_us) < float(_row(t, "standard").median_us) for t in segs.values()]
    out.append(Claim("§4.1", "FCA-MPC needs less computation time than standard MPC",
                     "yes" if all(faster) else ("partly" if any(faster) else "no"),
                     ", ".join(f"{n}: {fmt(float(_row(t, 'fca').median_us), 3)} vs "
                               f"{fmt(float(_row(t, 'standard').median_us), 3)} µs" for n, t in segs.items()),
                     "medians of the controller step on this machine (both QPs on piqp with the exact "
                     "active-set cache); the margin is a few per cent: both steps are dominated by the same "
                     "Python overhead, not by the QP dimension (2N vs 5N variables)"))
    return out


def _example2_claims(tab2: pd.DataFrame, slow: pd.DataFrame) -> list[Claim]:
    r = {k: tab2[tab2.key == k].iloc[0] for k in tab2.key}
    sl = {k: slow[slow.key == k].iloc[0] for k in slow.key}
    gap = {k: float(r[k].max_v_discrepancy) for k in ("dqp-eq32", "dfca-eq32", "dfca-eq33")}
    js = {k: float(r[k].J_s) for k in ("dqp-eq32", "dfca-eq32")}
    return [
        Claim("§4.2, Fig. 6(b)", "Dynamic QP allocation: discrepancy between desired and actual v (eq. 32)",
              "yes" if gap["dqp-eq32"] > 1e-6 else "no", f"max ‖v_d − Bu‖∞ = {fmt(gap['dqp-eq32'])}"),
        Claim("§4.2, Fig. 7(b)", "Dynamic FCA: no mismatch between desired and actual v",
              "yes" if max(gap["dfca-eq32"], gap["dfca-eq33"]) < 1e-9 else "no",
              f"max ‖v_d − Bu‖∞ = {fmt(gap['dfca-eq32'])} (eq. 32), {fmt(gap['dfca-eq33'])} (eq. 33)"),
        Claim("§4.2, Fig. 7(a)", "Dynamic FCA improves the transient response over dynamic QP (eq. 32)",
              "yes" if js["dfca-eq32"] < js["dqp-eq32"] else "no",
              f"J_s {fmt(js['dfca-eq32'])} (FCA) vs {fmt(js['dqp-eq32'])} (dynamic QP)"),
        Claim("§4.2", "With eq. 33, dynamic QP allocation leads to closed-loop instability",
              "yes" if r["dqp-eq33"].stability == "unstable" else "no",
              f"{r['dqp-eq33'].stability} (period-80 s reference: {sl['dqp-eq33'].stability})"),
        Claim("§4.2, Fig. 8", "With eq. 33, dynamic FCA-MPC maintains stability",
              "yes" if r["dfca-eq33"].stability != "unstable" else "no",
              f"{r['dfca-eq33'].stability} (period-80 s reference: {sl['dfca-eq33'].stability})",
              "both schemes fail together on the 20 s circle and succeed together on the 80 s one: "
              "the rate limits of eq. 33 (≤ 0.0005 N per sample) decide, not the allocator"),
    ]


def _domain_claims(doa: pd.DataFrame, est: pd.DataFrame | None) -> list[Claim]:
    fca = doa[doa.controller == "fca"].set_index("fault")
    ratios = {f: float(fca.loc[f, "area_fca_over_standard"]) for f in fca.index}
    larger = [v > 1 for v in ratios.values()]
    out = [Claim("§3.3, §4.3, Figs. 10-12",
                 "FCA enlarges the domain of attraction compared with standard MPC",
                 "yes" if all(larger) else ("partly" if any(larger) else "no"),
                 "projected area ratio FCA/standard: "
                 + ", ".join(f"{f} {fmt(v, 3)}" for f, v in ratios.items()),
                 "P ⊆ AMS: FCA's null-controllable region is inside standard MPC's (docs/theory.md §4)")]
    if est is None:
        return out
    # compare faults on the rays bounded under every fault and controller
    bounded = est.groupby("ray").status.apply(lambda s: bool((s == "ok").all()))
    rays = set(bounded[bounded].index)
    area = {}
    for (f, c), part in est[est.ray.isin(rays)].groupby(["fault", "controller"]):
        part = part.sort_values("theta")
        area[(f, c)] = shoelace(part[["y_0", "y_1"]].to_numpy())
    red = [(c, {f: area[(f, c)] / area[("none", c)] for f in ("tighter", "stuck") if (f, c) in area})
           for c in ("fca", "standard") if ("none", c) in area]
    smaller = {c: float((est[est.controller == c].pivot_table(index="ray", columns="fault", values="r_lo")
                         .pipe(lambda w: (w["stuck"] < w["none"])[w.index.isin(rays)])).mean())
               for c in ("fca", "standard")}
    ok = all(v < 1 for _, d in red for v in d.values())
    out.append(Claim("§4.3", "Actuator faults reduce the domain of attraction", "yes" if ok else "no",
                     "; ".join(f"{c}: " + ", ".join(f"{f}/none {fmt(v, 3)}" for f, v in d.items())
                               for c, d in red)
                     + "; rays where the stuck domain is smaller: "
                     + ", ".join(f"{c} {100 * v:.0f} %" for c, v in smaller.items()),
                     f"projected areas over the {len(rays)} of {est.ray.nunique()} rays bounded under every "
                     "fault and controller"))
    return out
