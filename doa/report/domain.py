"""Report sections on domains of attraction: Figs. 10-12, the dense-scan validation, the sweeps, the closing.

Data in, Markdown lines out (figures through the atomic writer).  Figs. 10-12 are drawn as the paper made
them (state-space rays projected into the output plane, their convex hull as the outer envelope) beside the
C⁺ slice, with the matched-weight FCA-MPC; the areas are given with and without capped rays; ``tighter`` is
checked to be ``none`` scaled by 1/2 from the radii.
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
                "hull_area": "hull area (every ray)",
                "hull_area_bounded": "hull area (no capped ray)",
                "capped": "sphere capped",
            }
        )
        rows = rows.merge(
            pa.drop(columns=["rays", "hull_area_lower_bound"]), on=["fault", "controller"], how="left"
        )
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
        "of mimo2x5, each boundary point r_lo d projected to y = C r_lo d; the outer envelope is the "
        "**convex "
        "hull** of the projected points (it needs no ordering of the rays, which sphere rays lack; it is an "
        "inner estimate of the projection of a convex domain).  **Slice** (`jobs/figs10-12.toml`): 64 grid "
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
            fig = plot_figs10_12(proj, est, fault, plant=plant, title=_verdict_title(fault, sa))
            for ext in ("png", "svg"):
                p = save_figure(
                    fig, figdir / f"fig{no}-{fault}-projection-slice.{ext}", dpi=110, bbox_inches="tight"
                )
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
            p = save_figure(
                fig, figdir / f"doa-{est.plant.iloc[0]}-{fault}.png", dpi=110, bbox_inches="tight"
            )
            pyplot().close(fig)
            L += [f"**Fig. {no}** ({name}).", "", f"![Fig. {no}]({rel(p)})", ""]
    return L


def _scan_one(plant, fault: str, controller: str, D: np.ndarray, n_radii: int):
    from doa.estimator.validation import ncr_check, radial_scan

    scan = radial_scan(plant, fault, controller, D, n_radii=n_radii)
    return scan.drop(columns=["outcomes"]), ncr_check(plant, fault, controller, D)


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
    frac = float((~scans.interval).mean())
    L = [
        "## Validation of the estimator where an exact answer exists",
        "",
        f"Computed at report time by `doa.estimator.validation` on {spec['plant']}: {spec['rays']} sphere rays (seed "
        f"{spec['seed']}) per fault and controller, each bisected and then simulated at {spec['radii']} "
        "equally "
        "spaced radii up to its NCR bound (`radial_scan`).  A ray is an *interval* when every converging "
        "radius "
        "lies below every non-converging one (the bisection's assumption); the bracket agrees when the "
        "bisection's [r_lo, r_hi] overlaps the scan's last converging and first failing radii.",
        "",
        f"**Non-interval rays: {100 * frac:.3g} % of {len(scans)}**; widest gap inside a converging set: "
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
