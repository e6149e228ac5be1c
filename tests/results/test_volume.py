"""Volumes with intervals that cover: sets of known volume in 2-14 dimensions (issue 20, item 2).

Each set is star-shaped with an analytic radial function ``r(d)``: a box ``|x_i| <= a_i``
(``r = min a_i / |d_i|``, ``V = 2^n prod a``), a cross-polytope ``sum |x_i| / a_i <= 1``
(``r = 1 / sum |d_i| / a_i``, ``V = 2^n prod a / n!``) and an ellipsoid (``r = 1 / |d / a|``,
``V = V_n prod a``).  The directions are the estimator's own ``sphere:K`` rays (randomised QMC), the
radii bisection brackets of relative width ``1e-3`` around the truth.  The protocol (K, seeds, semi-axes) is
fixed before looking at the outcome; docs/theory.md §13 gives the longer run.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.special import gammaln

from doa.estimator.rays import sphere_rays
from doa.results.volume import (
    log_unit_ball,
    radial_volume,
    ray_brackets,
    replicate_of,
    replicates,
    volume_ratio,
)

TOL = 1e-3


def shapes(n: int, spread: float = 0.3) -> dict:
    """``{name: (r(D), log V)}`` with semi-axes ``exp(U(-spread, spread))`` (seeded by the dimension)."""
    a = np.exp(np.random.default_rng(n).uniform(-spread, spread, n))
    log2a = n * math.log(2) + np.log(a).sum()
    return {"box": (lambda D: np.min(a / np.maximum(np.abs(D), 1e-300), axis=1), log2a),
            "cross": (lambda D: 1 / np.sum(np.abs(D) / a, axis=1), log2a - float(gammaln(n + 1))),
            "ellipsoid": (lambda D: 1 / np.linalg.norm(D / a, axis=1), log_unit_ball(n) + np.log(a).sum())}


def brackets(r: np.ndarray, rng) -> tuple[np.ndarray, np.ndarray]:
    """Return a bisection bracket ``[a, a / (1 - TOL)]`` holding ``r`` at a random place."""
    a = r * (1 - TOL * rng.uniform(size=r.size))
    return a, a / (1 - TOL)


def coverage(n: int, K: int, seeds: int, spread: float = 0.3) -> dict:
    hits = {}
    rep = replicate_of(np.arange(K), K)
    rng = np.random.default_rng(1000 + n)
    for s in range(seeds):
        D = sphere_rays(n, K, s).D
        for name, (rf, logV) in shapes(n, spread).items():
            v = radial_volume(*brackets(rf(D), rng), rep, n)
            hits[name] = hits.get(name, 0) + int(v.lo <= math.exp(logV) <= v.hi)
    return hits


@pytest.mark.parametrize("n", [2, 6, 10, 14])
def test_volume_interval_covers_known_volumes(n):
    """Nominal 95 %: covers in >= 90 % of 40 seeds (sphere:1024) for each set."""
    hits = coverage(n, 1024, 40)
    assert all(h >= 36 for h in hits.values()), hits


def test_ratio_interval_covers_a_known_ratio():
    """Two boxes in 6-D on the same rays: the paired ratio's interval covers prod(a_f) / prod(a_s)."""
    n, K = 6, 512
    rng = np.random.default_rng(5)
    a_f, a_s = np.exp(rng.uniform(-0.3, 0.3, n)), np.exp(rng.uniform(-0.3, 0.3, n))
    truth = float(np.prod(a_f / a_s))
    rep, hits = replicate_of(np.arange(K), K), 0
    for s in range(40):
        D = sphere_rays(n, K, s).D
        rf = np.min(a_f / np.abs(D), axis=1)
        rs = np.min(a_s / np.abs(D), axis=1)
        q = volume_ratio(*brackets(rf, rng), *brackets(rs, rng), rep, n)
        hits += q.lo <= truth <= q.hi
    assert hits >= 36


def test_interval_holds_the_bracket_and_inf():
    """Wide brackets widen the interval (it still holds the truth); an unbounded ray makes it open above."""
    n, K = 6, 256
    D = sphere_rays(n, K, 0).D
    rf, logV = shapes(n)["box"]
    r, rep = rf(D), replicate_of(np.arange(K), K)
    tight = radial_volume(r, r, rep, n)
    wide = radial_volume(0.8 * r, 1.25 * r, rep, n)
    assert wide.lo < tight.lo <= tight.value <= tight.hi < wide.hi
    assert wide.lo <= math.exp(logV) <= wide.hi
    assert wide.bracket_half > 0.5 and np.isnan(wide.rays_for_target)  # more rays cannot reach 10 %
    b = r.copy()
    b[3] = np.inf
    assert radial_volume(r, b, rep, n).hi == np.inf
    assert replicates(K) == 16 and np.bincount(rep).tolist() == [16] * 16


def test_ray_brackets_follow_the_status():
    """Brackets: ok [r_lo, r_hi]; capped [r_lo, inf); orbit_heuristic [r_lo, r_ncr]; undecided [0, r_ncr]."""
    st = np.array(["ok", "capped", "orbit_heuristic", "undecided", "no_equilibrium", "not_star_shaped"])
    a, b = ray_brackets(st, np.array([1.0, 5, 2, 1, 0, 3]), np.array([1.001, np.inf, 2.01, 1.5, 0, 3.003]),
                        np.array([4.0, np.inf, 9, 7, 8, 6]))
    assert a.tolist() == [1.0, 5, 2, 0, 0, 0] and b.tolist() == [1.001, np.inf, 9, 7, 0, 6]


# six decoupled modes 1.05 ... 1.3, |u_i| <= 1: the domain is the box |x_i| < 1 / (λ_i - 1)
BOX6 = str(Path(__file__).resolve().parents[1] / "plants" / "box6-box.toml")
BOX6_HALF = 1 / (np.array([1.05, 1.1, 1.15, 1.2, 1.25, 1.3]) - 1)


def box6_estimate(K: int):
    from doa import EstimateConfig, estimate

    return estimate(EstimateConfig(plant=BOX6, faults=("none",), controllers=("fca",), rays=f"sphere:{K}",
                                   tol=1e-3, jobs=1, out=None))


def check_box6(K: int) -> None:
    from doa.results.metrics import summarize

    df = box6_estimate(K)
    assert (df.status == "ok").all() and (df.decided_by == "terminal_set/ncr_bound").all()
    s = summarize(df).iloc[0]
    truth = float(np.prod(2 * BOX6_HALF))
    assert s.volume_lo <= truth <= s.volume_hi, (s.volume_lo, truth, s.volume_hi)


def test_box6_volume_interval_covers_the_box():
    """The estimator end to end on a plant whose domain is a known box (6-D): the interval holds it."""
    check_box6(128)


@pytest.mark.slow
def test_box6_volume_interval_covers_the_box_sphere512():
    check_box6(512)
