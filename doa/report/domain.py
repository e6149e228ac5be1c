"""Report sections on domains of attraction: Figs. 10-12, the dense-scan validation, the sweeps, the closing.

Data in, Markdown lines out (figures through the atomic writer).  Figs. 10-12 are drawn as the paper made
them (state-space rays projected into the output plane, the hull of the sampled boundary points, and the
true projection from its support search when computed) beside the C⁺ slice, with the matched-weight
FCA-MPC; the areas are given with and without capped rays; ``tighter`` is checked to be ``none`` scaled by
1/2 from the radii.  Figures are PNG (committed with the report), in a fixed layout.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from doa.core.atomic import save_figure
from doa.report.claims import fmt
from doa.results.tables import markdown_table

VALIDATION = {
    "plant": "mimo2x5",
    "faults": ("none", "tighter", "stuck"),
    "controllers": ("fca", "standard"),
    "rays": 16,
    "radii": 200,
    "seed": 0,
}
FIG_NO = {
    "none": ("10", "fault-free actuators"),
    "tighter": ("11", "tighter range"),
    "stuck": ("12", "stuck actuator"),
}


def _area_table(ev) -> pd.DataFrame:
    from doa.results.projection import projection_areas, slice_areas
    from doa.results.support import projection_summary

    sa = slice_areas(ev.slice)
    rows = sa.rename(
        columns={
            "area": "slice area (every ray)",
            "area_uncapped": "slice area (no capped ray)",
            "capped": "slice capped",
        }
    )
    if ev.projection is not None:
        pa = projection_areas(ev.projection).rename(
            columns={
                "hull_area": "hull of sampled points (every ray)",
                "hull_area_bounded": "hull of sampled points (no capped ray)",
                "capped": "sphere capped",
            }
        )
        rows = rows.merge(
            pa.drop(columns=["rays", "hull_area_lower_bound"]), on=["fault", "controller"], how="left"
        )
    if getattr(ev, "support", None) is not None:
        from doa.results.metrics import plane_outputs

        ps = projection_summary(ev.support, ev.projection, plane_outputs(ev.projection))
        ps = ps[["fault", "controller", "projection_area", "projection_area_outer"]].rename(
            columns={"projection_area": "projection (inner)",
                     "projection_area_outer": "projection (NCR outer)"}
        )
        rows = rows.merge(ps, on=["fault", "controller"], how="left")
    return rows.drop(columns=["rays", "rays_uncapped"])


def _verdict_title(fault: str, sa: pd.DataFrame) -> str:
    a = sa[sa.fault == fault].set_index("controller").area_uncapped
    no, name = FIG_NO.get(fault, ("", fault))
    if "fca" in a and "standard" in a:
        q = a["fca"] / a["standard"]
        who = "FCA-MPC's" if q > 1 else "standard MPC's"
        return f"Fig. {no} ({name}): {who} domain is larger (slice area FCA / standard {q:.3g})"
    return f"Fig. {no} ({name})"


def example3_section(ev, figdir: Path, rel) -> list[str]:
    """Figs. 10-12: projection beside slice, areas, homogeneity of ``tighter``, the matched weight."""
    from doa.figures.domain import plot_doa, plot_figs10_12, pyplot
    from doa.results.metrics import summarize
    from doa.results.projection import homogeneity, lq_equivalent_Rv, slice_areas

    est, proj = ev.slice, ev.projection
    from doa.plant.model import load_plant

    plant = load_plant(str(est.plant.iloc[0]))
    Rv = lq_equivalent_Rv(plant.B, plant.defaults.R_u)
    doa_sum = summarize(est[est.controller.isin(["fca", "standard"])])
    L = [
        "## Example 3: domains of attraction (§4.3, Figs. 10-12)",
        "",
        "The paper: 'although the binary search is done in the state space, the domain of attraction is "
        "projected into the 2-dimensional output spaces'.  **Projection** "
        "(`jobs/figs10-12-projection.toml`): "
        f"{proj.ray.nunique() if proj is not None else 0} quasi-uniform rays over the whole {plant.n}-D "
        "state space "
        "of mimo2x5, each boundary point r_lo d projected to y = C r_lo d; the dotted curve is the **hull of "
        "the sampled boundary points** (not the projection: a few outlying rays set it).  The **true "
        "projection** (drawn solid, when the job's `projection` key is set) comes from a support-function "
        "search: for each of the output directions w, the state-space ray maximising wᵀy of its certified "
        "boundary point (docs/theory.md §9); its hull of certified member points is an inner estimate, the "
        "NCR bound's exact projection an outer bound (unbounded for mimo2x5, whose NCR is a slab).  "
        "**Slice** (`jobs/figs10-12.toml`): 64 grid "
        "rays "
        "x = C⁺ y, every delay state zero — the view of the earlier report.  **Matched weight** "
        "(`jobs/figs10-12-slice-matched.toml`, `jobs/figs10-12-projection-matched.toml`): FCA-MPC with the "
        "LQ-equivalent R_v = (B R_u⁻¹ Bᵀ)⁻¹ = "
        f"{np.array2string(Rv, precision=4, separator=', ').replace(chr(10), '')} (R_u = I) instead of R_v "
        "= I, "
        "passed as the `R` parameter of `fca`: for every v, min{u'R_u u : Bu = v} = v'R_v v, so FCA-MPC then "
        "weighs v as standard MPC weighs the actuator vector producing it.  Outputs are dimensionless (the "
        "paper's z-domain model).",
        "",
        "Capped rays (standard MPC on θ = 0 and π of the slice: no divergence up to r_cap = 1e6, the ray "
        "excites "
        "no anti-stable mode) are drawn as arrows leaving the frame with their lower bound; areas are given "
        "through every ray (a capped ray at its lower bound: then the area is a lower bound) and without any "
        "capped ray (the rays capped for no controller, on which the FCA / standard ratios are taken).",
        "",
        markdown_table(_area_table(ev)),
        "",
        markdown_table(
            doa_sum[
                [
                    "fault",
                    "controller",
                    "rays",
                    "ok",
                    "capped",
                    "other",
                    "frac_fca_gt_standard",
                    "frac_certified",
                    "mean_r_over_ncr",
                ]
            ].dropna(axis=1, how="all")
        ),
    ]
    h = homogeneity(est[est.controller.isin(["fca", "standard", "fca-lq"])])
    hp = homogeneity(proj) if proj is not None else pd.DataFrame()
    L += [
        "**`tighter` is an exact scaling by 1/2 of `none`.**  Its box [−0.5, 0.5]⁵ is half the nominal "
        "[−1, 1]⁵; the MPC problems, the terminal set and the NCR are positively homogeneous in (x, "
        "limits), so "
        "every radius halves and every area is ¼ of the fault-free one (Fig. 11 is Fig. 10 at half scale, "
        "not "
        "a new experiment).  Checked from the numbers (rays `ok` under both faults):",
        "",
        markdown_table(
            pd.concat([h.assign(rays_kind="slice"), hp.assign(rays_kind="projection")], ignore_index=True)
        ),
        "",
    ]
    sa = slice_areas(est)
    for fault in est.fault.unique():
        no, name = FIG_NO.get(fault, ("", fault))
        if proj is not None:
            fig = plot_figs10_12(proj, est, fault, plant=plant, title=_verdict_title(fault, sa),
                                 support=getattr(ev, "support", None))
            p = save_figure(fig, figdir / f"fig{no}-{fault}-projection-slice.png", dpi=110)  # PNG: committed
            pyplot().close(fig)
            L += [
                f"**Fig. {no}** ({name}).  Paper: FCA-MPC's domain 'significantly larger' than standard "
                "MPC's.",
                "",
                f"![Fig. {no}]({rel(p)})",
                "",
            ]
        else:
            fig = plot_doa(est, fault, plant=plant)
            p = save_figure(fig, figdir / f"doa-{est.plant.iloc[0]}-{fault}.png", dpi=110)
            pyplot().close(fig)
            L += [f"**Fig. {no}** ({name}).", "", f"![Fig. {no}]({rel(p)})", ""]
    return L


def _scan_one(plant, fault: str, controller: str, D: np.ndarray, n_radii: int):
    from doa.estimator.validation import ncr_check, radial_scan

    scan = radial_scan(plant, fault, controller, D, n_radii=n_radii)
    return scan.drop(columns=["outcomes"]), ncr_check(plant, fault, controller, D)


def non_interval_headline(scans: pd.DataFrame, plant: str) -> str:
    """Return the validation's headline: share of non-interval rays, plant, worst (fault, controller).

    ``scans``: one row per scanned ray with ``fault``, ``controller`` and ``interval`` (bool).  The worst
    group is named so that a small overall share does not hide a group where most rays are not intervals.
    """
    bad = ~scans.interval.astype(bool)
    g = bad.groupby([scans.fault, scans.controller], sort=False).agg(["sum", "size"])
    f, c = (g["sum"] / g["size"]).idxmax()
    k, m = int(g.loc[(f, c), "sum"]), int(g.loc[(f, c), "size"])
    return (f"**Non-interval rays on {plant}: {100 * float(bad.mean()):.3g} % of {len(scans)}** "
            f"(the most: {k} of {m} under `{f}`, `{c}`; this scan covers {plant} only)")


def validation_section(jobs: int = 2, spec: dict | None = None) -> list[str]:
    """Dense radial scans and the exact NCR slab check of mimo2x5, computed now (doa.estimator.validation)."""
    from joblib import Parallel, delayed

    from doa.estimator.rays import sphere_rays
    from doa.estimator.validation import scan_summary
    from doa.plant.model import load_plant

    spec = {**VALIDATION, **(spec or {})}
    plant = load_plant(spec["plant"])
    D = sphere_rays(plant.n, spec["rays"], spec["seed"]).D
    combos = [(f, c) for f in spec["faults"] for c in spec["controllers"]]
    res = Parallel(n_jobs=jobs)(delayed(_scan_one)(plant, f, c, D, spec["radii"]) for f, c in combos)
    scans = pd.concat([r[0] for r in res], ignore_index=True)
    ncr = pd.concat([r[1] for r in res], ignore_index=True)
    summ = scan_summary(scans)
    exact = (
        ncr.groupby(["fault", "controller"], sort=False)
        .agg(
            rays=("ray", "size"),
            max_ncr_rel_err=("ncr_rel_err", "max"),
            r_lo_below_exact=("r_lo_below", "mean"),
        )
        .reset_index()
    )
    worst = summ.loc[summ.largest_gap_rel.idxmax()]
    L = [
        "## Validation of the estimator where an exact answer exists",
        "",
        f"Computed at report time by `doa.estimator.validation` on {spec['plant']}: {spec['rays']} "
        f"sphere rays (seed {spec['seed']}) per fault and controller, each bisected and then simulated at "
        f"{spec['radii']} "
        "equally "
        "spaced radii up to its NCR bound (`radial_scan`).  A ray is an *interval* when every converging "
        "radius "
        "lies below every non-converging one (the bisection's assumption); the bracket agrees when the "
        "bisection's [r_lo, r_hi] overlaps the scan's last converging and first failing radii.",
        "",
        f"{non_interval_headline(scans, spec['plant'])}; widest gap inside a converging set: "
        f"{fmt(worst.largest_gap_rel, 3)} of the scanned range (fault `{worst.fault}`, "
        f"`{worst.controller}`, ray "
        f"{int(worst.worst_ray)}).",
        "",
        markdown_table(summ.drop(columns=["plant"])),
        "The exact null-controllable region of mimo2x5 is a slab lo < w'x < hi (one real anti-stable "
        "eigenvalue, 1.07; docs/theory.md §4), computed independently from the admissible set's vertices "
        "(`exact_ncr_radius`); the estimator's r_ncr against it, and the share of rays whose r_lo lies "
        "inside:",
        "",
        markdown_table(exact),
        "",
    ]
    return L


def sweep_section(paths: dict, figdir: Path, rel) -> list[str]:
    """Beyond the paper: FCA-MPC versus standard MPC across horizons and stuck positions."""
    from doa.results.metrics import summarize
    from doa.sweep.figures import write_sweep_figures
    from doa.sweep.sweeps import read_sweep

    L = [
        "## Beyond the paper: horizon and stuck-position sweeps",
        "",
        "The paper compares the controllers at one setting.  `jobs/horizon-sweep.toml` repeats the slice of "
        "Figs. 10-12 for N ∈ {3, 5, 8, 10, 15, 20} (grid:32); `jobs/stuck-sweep.toml` sticks actuator 2 at "
        "−1 … 1 "
        "(step 0.25) with 64 quasi-uniform rays over the whole 14-D state space.  FCA wins: rays where "
        "FCA-MPC's "
        "r_lo exceeds standard MPC's by more than the tolerance (rays whose search ended not star-shaped are "
        "left out).",
        "",
    ]
    for key, cols in (
        (
            "horizon-sweep",
            [
                "N",
                "fault",
                "area_fca_over_standard",
                "frac_fca_gt_standard",
                "frac_certified",
                "mean_r_over_ncr",
            ],
        ),
        (
            "stuck-sweep",
            [
                "stuck_position",
                "fca_over_standard",
                "fca_over_standard_lo",
                "fca_over_standard_hi",
                "frac_fca_gt_standard",
                "frac_certified",
                "mean_r_over_ncr",
            ],
        ),
    ):
        if key not in paths:
            continue
        df = read_sweep(paths[key])
        table = summarize(df, df.attrs.get("infeasible"))
        fca = table[table.controller == "fca"][[c for c in cols if c in table.columns]]
        L += [
            f"**{key}** (`results/{Path(paths[key]).name}`; FCA rows; ratios FCA / standard):",
            "",
            markdown_table(fca),
        ]
        wins = fca.frac_fca_gt_standard.astype(float)
        measured = (
            f"FCA-MPC's r_lo exceeds standard MPC's on at most {100 * wins.max():.3g} % of the rays "
            f"at any point (mean {100 * wins.mean():.3g} %)"
        )
        if "area_fca_over_standard" in fca:
            a = fca.area_fca_over_standard.astype(float)
            measured += f"; projected-area ratio FCA / standard {a.min():.3g} to {a.max():.3g}"
        L += [f"Measured: {measured}.", ""]
        for p in write_sweep_figures(df, figdir, stem=f"sweep-{Path(paths[key]).stem}"):
            if p.suffix == ".png":
                L += [f"![{key}]({rel(p)})", ""]
    L += [
        "In 14 dimensions mean(r¹⁴) is dominated by the largest radius among 64 rays, so the volume ratios "
        "and their bootstrap intervals are wide; the per-ray win fractions are the robust comparison.",
        "",
    ]
    return L


def closing_sections() -> list[str]:
    """vol(P)/vol(AMS) and the README's assumptions table."""
    from doa.report.sections import assumptions_table, volume_ratios

    return [
        "## Feasible region versus attainable set",
        "",
        "vol(P)/vol(AMS) of the static pseudo-inverse allocator (QCAT's `vview` figure) at the nominal B "
        "and the plant's W_p; P ⊆ AMS always, so the ratio is ≤ 1.",
        "",
        markdown_table(volume_ratios()),
        "## Assumptions (values the paper does not give)",
        "",
        "From the README:",
        "",
        assumptions_table(),
    ]
