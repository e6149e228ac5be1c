"""``strata:K`` volumes with intervals that cover: sets of known volume in 2-14 dimensions (issue 20).

The whole scheme of :mod:`doa.estimator.strata` runs on analytic sets: bands of a proxy that is an outer
bound in the NCR's own form (intervals ``lo < g x < hi``, as ``r_ncr``), the pilot, the Neyman allocation from
the pilot's rows and the stratified estimator of :mod:`doa.results.stratified` with bisection brackets of
relative width ``1e-3`` around the true radius.  Sets and proxies: a box ``|x_i| <= a_i`` (proxy: the box, an
exact NCR as on tests/plants/box6-box.toml), a cross-polytope ``sum |x_i| / a_i <= 1`` (proxy: ``4 n`` of its
facets, sign vectors drawn once per dimension, and the box), an ellipsoid (proxy: its bounding box).
Semi-axes ``exp(U(-s, s))``; ``s = 1`` is strongly anisotropic (axes up to ~7 : 1).  The protocol was fixed
before looking at the outcome; docs/theory.md §13 gives the longer run and the proxies that mislead.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
from scipy.special import gammaln

from doa.estimator.strata import allocate, design
from doa.results.stratified import layout, stratified_mean, stratified_ratio, stratified_volume
from doa.results.volume import log_unit_ball

TOL = 1e-3


def interval_ncr(G: np.ndarray, half: np.ndarray):
    """An NCR-like outer bound ``-half < G x < half`` (what :func:`doa.estimator.strata.ncr_radii` reads)."""
    return SimpleNamespace(W=np.asarray(G, float), lo=-np.asarray(half, float), hi=np.asarray(half, float),
                           radius_rows=None)


def sets(n: int, spread: float) -> dict:
    """``{name: (r(D), log V, proxy NCR)}`` with semi-axes ``exp(U(-spread, spread))`` seeded by ``n``."""
    rng = np.random.default_rng(n)
    a = np.exp(rng.uniform(-spread, spread, n))
    log2a = n * math.log(2) + np.log(a).sum()
    box = interval_ncr(np.eye(n), a)
    S = np.vstack([np.eye(n)[0] * 0 + 1, rng.choice([-1.0, 1.0], size=(4 * n - 1, n))])
    facets = interval_ncr(np.vstack([S / a, np.eye(n)]), np.concatenate([np.ones(4 * n), a]))
    return {"box": (lambda D: np.min(a / np.maximum(np.abs(D), 1e-300), axis=1), log2a, box),
            "cross": (lambda D: 1 / np.sum(np.abs(D) / a, axis=1), log2a - float(gammaln(n + 1)), facets),
            "ellipsoid": (lambda D: 1 / np.linalg.norm(D / a, axis=1), log_unit_ball(n) + np.log(a).sum(),
                          box)}


def brackets(r: np.ndarray, rng) -> tuple[np.ndarray, np.ndarray]:
    a = r * (1 - TOL * rng.uniform(size=r.size))
    return a, a / (1 - TOL)


def rows(a, b, proxy, ray, controller="fca") -> pd.DataFrame:
    return pd.DataFrame({"fault": "none", "controller": controller, "ray": ray, "status": "ok", "r_lo": a,
                         "r_hi": b, "r_ncr": proxy})


def strata_run(n: int, K: int, seed: int, rf, ncr, rng, pool: int):
    """Run the two stages on an analytic set: ``(Volume, design)``, bands and weight pool of ``seed``."""
    d = design(K, n, seed, [ncr], pool=pool)
    D1 = d.stage_directions(1)
    a1, b1 = brackets(rf(D1), rng)
    full = allocate(d, rows(a1, b1, d.proxy(D1), np.arange(len(D1))), n)
    a2, b2 = brackets(rf(full.stage_directions(2)), rng)
    a, b = np.concatenate([a1, a2]), np.concatenate([b1, b2])
    return stratified_volume(a, b, np.arange(K), full.record(), n), full


def coverage(n: int, K: int, seeds: int, spread: float, pool: int) -> dict:
    hits = {}
    rng = np.random.default_rng(2000 + n)
    for name, (rf, logV, ncr) in sets(n, spread).items():
        for s in range(seeds):
            v, _ = strata_run(n, K, s, rf, ncr, rng, pool)
            hits[name] = hits.get(name, 0) + int(v.lo <= math.exp(logV) <= v.hi)
    return hits


# slow: the fast twin is tests/results/test_stratified.py::test_strata_interval_covers_known_volumes[2]
@pytest.mark.parametrize("n", [2, pytest.param(14, marks=pytest.mark.slow)])
def test_strata_interval_covers_known_volumes(n):
    """Nominal 95 %: covers in >= 90 % of 20 seeds (strata:512; every seed its own bands and 2^14-pool).

    At strata:128 (four pilot rays a band) it does not hold: 17 of 20 seeds for the 14-D cross-polytope and
    the 6-D ellipsoid (docs/theory.md §13a gives the longer run at both counts).  One weight pool shared by
    all seeds is no test of the interval: its error is one draw (a 14-D box covered 16 of 20 so).
    """
    hits = coverage(n, 512, 20, 0.3, 2**14)
    assert all(h >= 18 for h in hits.values()), hits


SHORT = pytest.mark.xfail(strict=True, reason="measured: box 94, cross-polytope 81, ellipsoid 89 of 100 "
                          "(sphere:512 on the same sets: 86, 77, 98); docs/theory.md §13a")


@pytest.mark.slow
@pytest.mark.parametrize("n,spread", [(2, 0.3), (6, 0.3), (10, 0.3), (14, 0.3), (6, 1.0),
                                      pytest.param(14, 1.0, marks=SHORT)])
def test_strata_interval_covers_known_volumes_long(n, spread):
    """The longer run: 100 seeds at strata:512, every seed its own bands and weight pool (2^16).

    The 14-D sets with axes up to ~7 : 1 fall short (strict xfail: it fails the day they cover).
    """
    hits = coverage(n, 512, 100, spread, 2**16)
    assert all(h >= 90 for h in hits.values()), hits


def test_strata_ratio_interval_covers_a_known_ratio():
    """Two boxes in 6-D on the same strata rays: the paired ratio's interval covers prod(a_f) / prod(a_s)."""
    n, K = 6, 128
    rng = np.random.default_rng(5)
    a_f, a_s = np.exp(rng.uniform(-0.3, 0.3, n)), np.exp(rng.uniform(-0.3, 0.3, n))
    proxy = interval_ncr(np.eye(n), np.maximum(a_f, a_s))
    hits = 0
    for s in range(20):
        d = design(K, n, s, [proxy], pool=2**14)
        D1 = d.stage_directions(1)
        rf = lambda D: np.min(a_f / np.abs(D), axis=1)  # noqa: E731
        rs = lambda D: np.min(a_s / np.abs(D), axis=1)  # noqa: E731
        f1, s1 = brackets(rf(D1), rng), brackets(rs(D1), rng)
        pilot = pd.concat([rows(*f1, d.proxy(D1), np.arange(len(D1))),
                           rows(*s1, d.proxy(D1), np.arange(len(D1)), "standard")])
        full = allocate(d, pilot, n)
        D2 = full.stage_directions(2)
        f2, s2 = brackets(rf(D2), rng), brackets(rs(D2), rng)
        cat = lambda x, y: np.concatenate([x, y])  # noqa: E731
        q = stratified_ratio(cat(f1[0], f2[0]), cat(f1[1], f2[1]), cat(s1[0], s2[0]), cat(s1[1], s2[1]),
                             np.arange(K), full.record(), n)
        hits += q.lo <= float(np.prod(a_f / a_s)) <= q.hi
    assert hits >= 18


def test_layout_and_a_constant():
    """Ray ids run band after band, pilot then stage 2; a constant ``y`` is estimated exactly, error 0."""
    rec = {"pilot": [2, 3], "extra": [4, 1], "pool": 100, "pool_counts": [60, 40]}
    band, stage = layout(rec, np.arange(10))
    assert band.tolist() == [0, 0, 1, 1, 1, 0, 0, 0, 0, 1]
    assert stage.tolist() == [1] * 5 + [2] * 5
    Y, se, _, share = stratified_mean(np.full(10, 3.0), band, stage, rec)
    assert Y == pytest.approx(3.0) and se == pytest.approx(0.0, abs=1e-12)
    assert share.sum() == pytest.approx(1.0)
    # band means 1 and 5, weights 0.6 / 0.4: 0.6 + 2 = 2.6, whatever the counts per stage
    y = np.where(band == 0, 1.0, 5.0)
    assert stratified_mean(y, band, stage, rec)[0] == pytest.approx(2.6)


def test_an_unbounded_ray_opens_the_interval():
    """A capped ray (upper end inf) gives an infinite upper end; the lower end stays finite."""
    rec = {"pilot": [4, 4], "extra": [4, 4], "pool": 100, "pool_counts": [50, 50]}
    a = np.linspace(1, 2, 16)
    b = a * 1.001
    b[5] = np.inf
    v = stratified_volume(a, b, np.arange(16), rec, 3)
    assert v.hi == np.inf and 0 < v.lo < v.value < np.inf
