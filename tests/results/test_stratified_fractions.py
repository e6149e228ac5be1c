"""Per-ray means and fractions of ``strata:K`` rays are design-weighted (docs/theory.md §13a, issue 20).

``strata`` rays are drawn at unequal rates per band of the NCR's radius (equal pilot counts per band, then
Neyman), so a plain average over the rays as drawn over-weights the bands that got many rays.  The truth here
is analytic: in 6-D with the slab ``|x_1| < 1`` as NCR (``r_ncr = 1 / |d_1|``, as mimo2x5's), the bands are
bands of ``|d_1|``, and for uniform directions ``d_1² ~ Beta(1/2, 5/2)``, so the share of the sphere where
``|d_1| < c`` is ``I_{c²}(1/2, 5/2)`` and ``E[min(0.9, 20 |d_1|)]`` is a one-dimensional integral.
"""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
from scipy.integrate import quad
from scipy.special import betainc, betaincinv, gammaln

from doa import EstimateConfig, estimate
from doa.estimator.strata import allocate, design
from doa.results.metrics import summarize, wilson
from doa.results.stratified import design_fraction, design_mean, wilson_score

N, K, TOL = 6, 512, 1e-3
SLAB = SimpleNamespace(W=np.eye(N)[:1], lo=-np.ones(1), hi=np.ones(1), radius_rows=None)
SHARE = 0.2  # of the sphere where FCA-MPC's radius is the larger: |d_1| < C, the top bands
C = math.sqrt(betaincinv(0.5, (N - 1) / 2, SHARE))


def r_std(D):
    return np.minimum(0.9 / np.abs(D[:, 0]), 20.0)  # r / r_ncr = min(0.9, 20 |d_1|)


def r_fca(D):
    return r_std(D) * np.where(np.abs(D[:, 0]) < C, 1.2, 0.9)


def rows(D, ray, r, controller):
    df = pd.DataFrame({"fault": "none", "controller": controller, "ray": ray, "status": "ok", "r_lo": r,
                       "r_hi": r / (1 - TOL), "r_ncr": 1 / np.abs(D[:, 0])})
    for i in range(N):
        df[f"d_{i}"] = D[:, i]
    return df


def synthetic(seed: int):
    """A strata:512 run on the analytic pair (pilot, allocation, stage 2), as a results frame, and its D."""
    d = design(K, N, seed, [SLAB], pool=2**14)
    D1 = d.stage_directions(1)
    ray1 = np.arange(len(D1))
    pilot = pd.concat([rows(D1, ray1, r_fca(D1), "fca"), rows(D1, ray1, r_std(D1), "standard")])
    full = allocate(d, pilot, N)
    D = np.concatenate([D1, full.stage_directions(2)])
    df = pd.concat([rows(D, np.arange(K), r_fca(D), "fca"), rows(D, np.arange(K), r_std(D), "standard")])
    df.attrs.update(config={"rays": f"strata:{K}", "tol": TOL}, ray_strata=full.record())
    return df, D


def test_weighted_fraction_and_mean_against_the_analytic_truth():
    """20 seeds: the weighted ``frac_fca_gt_standard`` interval covers the share 0.2 in >= 18; the plain
    Wilson interval over the rays as drawn (the old summary) covers it in <= 2 (measured 0 of 100: the top
    bands hold 20 % of the sphere and ~60 % of the rays).  A fraction that does not follow the bands
    (``d_2 > 0``, share 1/2) is covered as well.  ``mean_r_over_ncr`` (standard MPC's rows): the seeds'
    average within 0.005 of the integral (plain: off by more than 0.03; 100 seeds gave 0.8656 weighted,
    0.8144 plain, truth 0.8656)."""
    dens = math.exp(math.log(2) + gammaln(N / 2) - 0.5 * math.log(math.pi) - gammaln((N - 1) / 2))
    truth_q = quad(lambda t: min(0.9, 20 * t) * dens * (1 - t * t) ** ((N - 3) / 2), 0, 1, points=[0.045])[0]
    assert betainc(0.5, (N - 1) / 2, C * C) == pytest.approx(SHARE, rel=1e-12)
    cover = plain = across = 0
    means, plain_means = [], []
    for seed in range(20):
        df, D = synthetic(seed)
        table = summarize(df).set_index("controller")
        s, std = table.loc["fca"], table.loc["standard"]
        cover += s.frac_lo <= SHARE <= s.frac_hi
        lo, hi = wilson(int((np.abs(D[:, 0]) < C).sum()), K)  # rays in the region, as drawn
        plain += lo <= SHARE <= hi
        _, lo, hi, used = design_fraction((D[:, 1] > 0).astype(float), np.arange(K), df.attrs["ray_strata"])
        across += lo <= 0.5 <= hi
        assert used == K
        means.append(std.mean_r_over_ncr)
        plain_means.append(float(np.minimum(0.9, 20 * np.abs(D[:, 0])).mean()))
        want = float(np.minimum(0.9, 20 * np.abs(D[:, 0])).min())
        assert std.min_r_over_ncr == pytest.approx(want, rel=1e-12)  # a minimum over the rays: no weights
    assert cover >= 18 and across >= 18, (cover, across)
    assert plain <= 2, plain
    assert abs(np.mean(means) - truth_q) < 0.005, (np.mean(means), truth_q)
    assert abs(np.mean(plain_means) - truth_q) > 0.03, np.mean(plain_means)


def test_equal_weights_are_the_plain_mean_and_wilson():
    """Bands with rays in proportion to their shares and one stage: the plain mean, Wilson at n = K."""
    rec = {"pilot": [6, 2], "extra": None, "pool": 400, "pool_counts": [300, 100]}
    x = np.array([1, 0, 1, 1, 0, 0, 1, 0], float)
    m, se, _, n_kish = design_mean(x, np.arange(8), rec)
    assert m == pytest.approx(x.mean()) and n_kish == pytest.approx(8.0)
    # the fraction's effective size is capped by n_Kish: the interval is at least Wilson's over K rays
    p, lo, hi, used = design_fraction(x, np.arange(8), rec)
    want = wilson(4, 8)
    assert p == 0.5 and used == 8 and lo <= want[0] + 1e-12 and hi >= want[1] - 1e-12


def test_all_rays_agree_kish_wilson_and_left_out_rays():
    """``p = 1``: the plug-in se is 0, the interval is Wilson's at ``n_Kish = 1 / Σ ω_i²`` computed by hand
    from the band shares and counts.  NaN rays are left out as a ratio of means: with band 1's stage-2 rays
    undefined, band 1 is defined with estimated probability ``λ = 1/3``, so ``E[x | defined] = 0.75 / (0.75 +
    0.25 / 3) = 0.9`` (band 0 all 1, band 1 all 0)."""
    rec = {"pilot": [4, 4], "extra": [4, 12], "pool": 1000, "pool_counts": [750, 250]}
    lam = 8 / 24
    w = np.array([0.75, 0.25])
    omega = np.concatenate([np.full(4, w[0] * lam / 4), np.full(4, w[1] * lam / 4),
                            np.full(4, w[0] * (1 - lam) / 4), np.full(12, w[1] * (1 - lam) / 12)])
    n_kish = omega.sum() ** 2 / (omega**2).sum()
    p, lo, hi, used = design_fraction(np.ones(24), np.arange(24), rec)
    assert p == pytest.approx(1.0) and used == 24
    assert (lo, hi) == pytest.approx(wilson_score(1.0, n_kish))
    assert design_mean(np.ones(24), np.arange(24), rec)[3] == pytest.approx(n_kish)
    # band 0 all 1, band 1 all 0: w_0 = 0.75; then band 1's stage-2 rays left out
    x = np.array([1] * 4 + [0] * 4 + [1] * 4 + [0] * 12, float)
    assert design_mean(x, np.arange(24), rec)[0] == pytest.approx(0.75)
    x[12:] = np.nan
    assert design_mean(x, np.arange(24), rec)[0] == pytest.approx(0.75 / (0.75 + 0.25 * lam))
    assert design_fraction(x, np.arange(24), rec)[3] == 12


def by_hand(x: np.ndarray, band: np.ndarray, stage: np.ndarray, rec: dict) -> float:
    """``Σ ŵ_h c_h(x 1_def) / Σ ŵ_h c_h(1_def)``, ``c_h = λ mean_pilot + (1 - λ) mean_stage2``, in pandas."""
    lam = sum(rec["pilot"]) / (sum(rec["pilot"]) + sum(rec["extra"]))
    w = np.asarray(rec["pool_counts"], float) / rec["pool"]
    f = pd.DataFrame({"num": np.nan_to_num(x), "den": (~np.isnan(x)).astype(float), "band": band,
                      "stage": stage})
    c = f.groupby(["band", "stage"]).mean().unstack("stage")
    num = (w * (lam * c["num"][1] + (1 - lam) * c["num"][2])).sum()
    return float(num / (w * (lam * c["den"][1] + (1 - lam) * c["den"][2])).sum())


def test_a_real_strata_estimate_summary_is_the_band_weighted_one(tmp_path):
    """mimo2x5 at strata:32 (fca and standard, fault-free, tol 1e-3): ``mean_r_over_ncr`` and
    ``frac_fca_gt_standard`` are the band-weighted means computed by hand, each ray's band found again from
    its rows (``log max r_ncr`` against the stored thresholds) and checked against the stored counts;
    the fraction lies in its interval and ``min_r_over_ncr`` is the plain minimum."""
    df = estimate(EstimateConfig(plant="mimo2x5", faults=("none",), controllers=("fca", "standard"),
                                 rays="strata:32", tol=TOL, jobs=1, out=str(tmp_path / "m.parquet")))
    rec = df.attrs["ray_strata"]
    rec = json.loads(rec) if isinstance(rec, str) else rec
    f = df[df.controller == "fca"].sort_values("ray").reset_index(drop=True)
    s_ = df[df.controller == "standard"].sort_values("ray").reset_index(drop=True)
    p = np.maximum(f.r_ncr.to_numpy(), s_.r_ncr.to_numpy())
    band = np.searchsorted(np.asarray(rec["thresholds"]), np.log(p), side="right")
    stage = np.where(f.ray.to_numpy() < sum(rec["pilot"]), 1, 2)
    for st, counts in ((1, rec["pilot"]), (2, rec["extra"])):
        assert np.bincount(band[stage == st], minlength=len(counts)).tolist() == counts
    table = summarize(df).set_index("controller")
    for ctl, part in (("fca", f), ("standard", s_)):
        q = np.where(np.isfinite(part.r_ncr), part.r_lo / part.r_ncr, np.nan)
        assert table.loc[ctl, "mean_r_over_ncr"] == pytest.approx(by_hand(q, band, stage, rec), rel=1e-12)
        assert table.loc[ctl, "min_r_over_ncr"] == pytest.approx(np.nanmin(q), rel=1e-12)
    both = f.status.isin(["ok", "capped"]).to_numpy() & s_.status.isin(["ok", "capped"]).to_numpy()
    hit = np.where(both, (f.r_lo > s_.r_lo * (1 + TOL)).astype(float), np.nan)
    row = table.loc["fca"]
    assert row.frac_fca_gt_standard == pytest.approx(by_hand(hit, band, stage, rec), rel=1e-12)
    assert row.frac_lo <= row.frac_fca_gt_standard <= row.frac_hi
