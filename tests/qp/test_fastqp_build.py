"""Active-set cache entries (doa.qp.fastqp) against the KKT system, the PDAS step and the byte bound."""

import numpy as np
import pytest

from doa.estimator.bisection import ClosedLoop, search_ray
from doa.estimator.rays import make_rays
from doa.qp.fastqp import ActiveSetCache


def _random_sides(rng, cache, n_active):
    sides = np.zeros(cache.q, dtype=np.int8)
    rows = rng.choice(cache.q, n_active, replace=False)
    sides[rows] = rng.choice(np.array([-1, 1], dtype=np.int8), n_active)
    return sides


def _fields(res):
    return (res.r_lo, res.r_hi, res.r_ncr, res.status, res.n_sims, res.n_steps, res.n_bisect)


@pytest.mark.parametrize("controller", ["fca", "standard"])
def test_entry_is_the_kkt_solution_of_its_active_set(mimo, controller):
    """An entry's z, inactive-row margins and signed multipliers equal a dense KKT solve (numpy).

    Random active sets of the mimo2x5 QP, random states.
    """
    loop = ClosedLoop(mimo, "stuck", controller)
    qp = loop.ctl.qp
    cache = ActiveSetCache(qp.P, qp.Lx, qp.c0, qp.G, qp.lo, qp.hi)
    G, lo, hi = qp.constraint_rows()
    nz = qp.P.shape[0]
    rng = np.random.default_rng(1)
    checked = 0
    for _ in range(40):
        sides = _random_sides(rng, cache, int(rng.integers(1, nz // 2)))
        e = cache.build(sides)
        if e is None:
            continue
        rows = np.flatnonzero(sides)
        if np.linalg.matrix_rank(G[rows]) < rows.size:  # dependent rows (fca): no unique multipliers
            continue
        b = np.where(sides[rows] > 0, hi[rows], lo[rows])
        for x in rng.normal(size=(3, qp.Lx.shape[1])) * 10:
            K = np.block([[qp.P, G[rows].T], [G[rows], np.zeros((rows.size, rows.size))]])
            sol = np.linalg.solve(K, np.concatenate([-(qp.Lx @ x + qp.c0), b]))
            z, lam = sol[:nz], sol[nz:]
            v = e.Mx @ x + e.m0
            np.testing.assert_allclose(v[:nz], z, atol=1e-8 * max(1.0, np.abs(z).max()))
            g = G[e.free] @ z
            nf = e.nfree
            scale = max(1.0, np.abs(g).max(), np.abs(lam).max())
            np.testing.assert_allclose(v[nz:nz + nf], hi[e.free] - g + cache.primal_tol, atol=1e-8 * scale)
            np.testing.assert_allclose(v[nz + nf:nz + 2 * nf], g - lo[e.free] + cache.primal_tol,
                                       atol=1e-8 * scale)
            signed = ~(lo[rows] == hi[rows])
            np.testing.assert_allclose(v[nz + 2 * nf:], (sides[rows] * lam)[signed] + cache.dual_tol,
                                       atol=1e-8 * scale)
            checked += 1
    assert checked >= 20


def test_primal_dual_step_matches_its_definition(mimo):
    """step_sides follows the PDAS step's definition.

    Every violated upper (lower) inactive row becomes active at its upper (lower) bound, every row of a
    wrong-signed checked multiplier inactive; all other rows keep their side.
    """
    loop = ClosedLoop(mimo, "stuck", "standard")
    cache = loop.ctl.qp.cache
    nz = cache.nz
    rng = np.random.default_rng(2)
    changed = 0
    for _ in range(60):
        e = cache.build(_random_sides(rng, cache, int(rng.integers(0, 12))))
        if e is None:
            continue
        x = rng.normal(size=cache.Kz.shape[1]) * 20
        v = e.Mx @ x + e.m0
        nf = e.nfree
        want = e.sides.copy()
        want[e.free[v[nz:nz + nf] < 0]] = 1
        want[e.free[v[nz + nf:nz + 2 * nf] < 0]] = -1
        want[e.signed[v[nz + 2 * nf:] < 0]] = 0
        got = cache.step_sides(e, v)
        np.testing.assert_array_equal(got, want)
        assert got.dtype == np.int8 and e.sides.tobytes() == e.key  # the entry's own sides untouched
        changed += int((got != e.sides).any())
    assert changed >= 20


def test_cache_bytes_are_the_cached_entries_arrays_and_stay_bounded(mimo):
    """The byte count is the cached entries' arrays and fused maps, within the bound plus one entry.

    A small bound makes the cache evict; the ray searches stay those of a cache with the default bounds.
    """
    loop = ClosedLoop(mimo, "stuck", "standard")
    qp = loop.ctl.qp
    bound = 600e3
    small = ActiveSetCache(qp.P, qp.Lx, qp.c0, qp.G, qp.lo, qp.hi, max_bytes=bound)
    qp.cache = loop.fused.cache = small
    ref = ClosedLoop(mimo, "stuck", "standard")
    D = make_rays("sphere:6", mimo.C, 0, (0, 1), None).D
    biggest = 0
    for d in D:
        assert _fields(search_ray(loop, d)) == _fields(search_ray(ref, d))  # eviction changes no decision
        live = list(small.sets.values())
        arrays = sum(e.Mx.nbytes + e.m0.nbytes + (e.aux[0].nbytes if e.aux is not None else 0) for e in live)
        assert small.nbytes == arrays == sum(e.nbytes for e in live)
        biggest = max([biggest] + [e.nbytes for e in live])
        assert small.nbytes <= bound + biggest
    assert small.n_pdas + small.n_learned > len(small.sets)  # more sets were built than kept: it evicted
    assert any(e.aux is not None for e in small.sets.values())


@pytest.mark.parametrize("controller", ["fca", "standard"])
def test_rank_test_is_the_pivot_rule_with_the_largest_pivot(mimo, controller):
    """build() refuses an active set iff the documented pivot rule, evaluated in full, refuses it.

    The rule on ``M = G_A P⁻¹ G_A'`` (the cache's own matrix, factored by LAPACK as build does): more active
    rows than variables, M not positive definite, or its smallest Cholesky pivot at most RANK_TOL times
    max(1, its largest).  build skips the largest pivot when the smallest clears ``piv_bound``, a bound on
    every pivot; the bound must hold and no decision may change.  Random active sets of mimo2x5 (the fca
    QP has dependent rows: some sets are refused).
    """
    from scipy.linalg.lapack import dpotrf

    from doa.qp.fastqp import RANK_TOL

    qp = ClosedLoop(mimo, "stuck", controller).ctl.qp
    rng = np.random.default_rng(3)
    refused = kept = 0
    for _ in range(300):
        cache = ActiveSetCache(qp.P, qp.Lx, qp.c0, qp.G, qp.lo, qp.hi)
        sides = _random_sides(rng, cache, int(rng.integers(1, cache.q)))
        rows = np.flatnonzero(sides)
        bad = rows.size > cache.nz
        if not bad:
            c, info = dpotrf(cache.GPiG[np.ix_(rows, rows)], lower=False)
            piv = np.diag(c)
            bad = info != 0 or piv.min() <= RANK_TOL * max(1.0, piv.max())
            if info == 0:
                assert piv.max() <= cache.piv_bound
        assert (cache.build(sides) is None) == bad
        refused += bad
        kept += not bad
    assert kept >= 100 and (refused >= 20 or controller == "standard")  # box rows: never dependent
