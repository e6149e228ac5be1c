"""The per-ray search against a plain bisection of the same rays (the definition of its result).

``search_ray`` runs the radius an all-converging bisection ends on first, and any guess, then simulates only
the radii those runs do not imply.  Its bracket must be the one a plain bisection of ``[0, r_ncr]`` ends on
whenever the converging radii form an interval, and the plain bisection's when a final end contradicts that.
"""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from doa.estimator.bisection import (
    BOUNDED,
    BOUNDED_BAND,
    CONVERGED,
    DIVERGED,
    MAX_HALVINGS,
    NOT_IN_DOMAIN,
    NOT_STAR,
    OK,
    ORBIT_HEURISTIC,
    SOLVER_FAILED,
    STAR_CHECK,
    UNDECIDED,
    path_end,
    search_ray,
)
from doa.estimator.rays import make_rays
from doa.loop.closedloop import ClosedLoop
from doa.plant.model import load_plant


class _Loop:
    """A closed loop whose outcome is a known function of the radius; counts the radii it simulates."""

    max_steps = 10

    def __init__(self, outcome, r_ncr):
        self.outcome = outcome
        self.ncr = SimpleNamespace(radius=lambda d: r_ncr)
        self.radii = []

    def run(self, x0, budget=None):
        r = float(np.linalg.norm(x0))
        self.radii.append(r)
        return self.outcome(r), 1

    def classify(self, band=True):
        return UNDECIDED, 0


# what decided r_hi in the reference, written out from the vocabulary of doa.core.outcomes
_UPPER = {"r_ncr": "ncr_bound", DIVERGED: "ncr_exit", BOUNDED: "cycle_test", BOUNDED_BAND: "band_test",
          UNDECIDED: "budget", "infeasible": "infeasible", SOLVER_FAILED: "solver"}


def _plain(outcome, r_ncr, tol):
    """Bisect ``[0, r_ncr]`` simulating every midpoint, then star-check: the reference search.

    Returns ``(r_lo, r_hi, status, r_undecided, r_bounded, decided_by)``; a bracket whose upper end is an
    orbit test (bounded) is ``orbit_heuristic``, never ``ok``.
    """
    lo, hi, upper, n = 0.0, r_ncr, "r_ncr", 0
    seen = {}
    status = OK

    def note(out, r):
        kind = BOUNDED if out == BOUNDED_BAND else out
        if kind in (UNDECIDED, BOUNDED):
            seen[kind] = min(seen.get(kind, math.inf), r)

    while hi - lo > tol * hi:
        if lo == 0 and n >= MAX_HALVINGS:
            break
        r = 0.5 * (lo + hi)
        out = outcome(r)
        n += 1
        note(out, r)
        if out == CONVERGED:
            lo = r
        elif out in NOT_IN_DOMAIN:
            hi, upper = r, out
        else:
            status, upper = SOLVER_FAILED, SOLVER_FAILED
            break
    if status == OK and (upper == UNDECIDED or lo == 0):
        status = UNDECIDED
    if status == OK:
        for f in STAR_CHECK:
            out = outcome(f * lo)
            note(out, f * lo)
            if out != CONVERGED:
                status = NOT_STAR if out in (DIVERGED, BOUNDED, BOUNDED_BAND) else (
                    UNDECIDED if out == UNDECIDED else SOLVER_FAILED)
                break
    if status == OK and upper in (BOUNDED, BOUNDED_BAND):
        status = ORBIT_HEURISTIC
    decided = f"{'none' if lo == 0 else 'terminal_set'}/{_UPPER[upper]}"
    return lo, hi, status, seen.get(UNDECIDED, math.nan), seen.get(BOUNDED, math.nan), decided


def _once(loop):
    """Each radius simulated once (twice when undecided: the retry with a longer budget)."""
    radii, counts = np.unique(loop.radii, return_counts=True)
    return all(n == (2 if loop.outcome(r) == UNDECIDED else 1) for r, n in zip(radii, counts, strict=True))


def _fields(res):
    return res.r_lo, res.r_hi, res.status, res.r_undecided, res.r_bounded, res.decided_by


def _interval(b, above=DIVERGED):
    return lambda r: CONVERGED if r < b else above


D = np.array([1.0, 0.0])


def test_path_end_is_the_all_converging_bisection():
    """``path_end`` toward r_ncr is the plain bisection's end if nothing diverges (same arithmetic)."""
    for tol in (1e-3, 1e-4, 0.3):
        lo, hi = path_end(0.0, 7.3, tol, 7.3)
        k = math.ceil(math.log2(1 / tol))
        assert hi == 7.3 and lo == pytest.approx(7.3 * (1 - 2.0 ** -k), rel=1e-15)
        ref = _plain(_interval(math.inf), 7.3, tol)
        assert lo == ref[0]  # the bisection's own float arithmetic, bit for bit


@pytest.mark.parametrize("b", [0.31, 2.0, 5.5, 7.299, 7.3 * (1 - 2.0 ** -11), 7.3])
@pytest.mark.parametrize("above", [DIVERGED, BOUNDED, UNDECIDED])
def test_interval_rays_end_on_the_plain_bisection(b, above):
    """An interval of converging radii: the plain bisection's bracket, status and seen radii, any guess."""
    tol, r_ncr = 1e-3, 7.3
    out = _interval(b, above)
    for guess in (None, 0.5 * b, 0.95 * b, 0.995 * b, b, 1.005 * b, 1.01 * b, 1.3 * b, 3.0):
        loop = _Loop(out, r_ncr)
        res = search_ray(loop, D, tol=tol, r_guess=guess)
        assert _fields(res) == pytest.approx(_plain(out, r_ncr, tol), nan_ok=True)
        assert _once(loop) and len(loop.radii) == res.n_sims


def test_runs_saved():
    """One bisection run if the probe converges, two for a right guess, else the probe and the plain count."""
    tol, r_ncr = 1e-4, 10.0
    top = path_end(0.0, r_ncr, tol, r_ncr)[0]
    loop = _Loop(_interval(math.inf), r_ncr)  # never diverges below r_ncr: one bisection run
    res = search_ray(loop, D, tol=tol)
    assert (res.r_lo, res.r_hi, res.status) == (top, r_ncr, OK)
    assert (res.n_bisect, res.n_sims) == (1, 1 + len(STAR_CHECK))
    loop = _Loop(_interval(3.3), r_ncr)  # a good guess: the two ends of its bracket
    res = search_ray(loop, D, tol=tol, r_guess=3.3001)
    assert res.n_bisect == 2
    assert _fields(res) == pytest.approx(_plain(_interval(3.3), r_ncr, tol), nan_ok=True)
    loop = _Loop(_interval(3.3), r_ncr)  # no guess: the probe, then the plain bisection's runs
    res = search_ray(loop, D, tol=tol)
    assert res.n_bisect == 1 + math.ceil(math.log2(r_ncr / (tol * res.r_hi)))  # width r_ncr 2^-j <= tol r_hi


def test_rays_that_are_not_intervals_keep_a_certified_bracket():
    """Holes in the converging radii: a certified bracket, and the plain bisection's result.

    The result may differ only if a radius the plain bisection simulates, and this search does not,
    contradicts what this search's own runs imply.
    """
    rng = np.random.default_rng(3)
    tol, r_ncr = 1e-3, 8.0
    differ = 0
    for _ in range(300):
        edges = np.sort(rng.uniform(0, r_ncr, 2 * rng.integers(1, 4)))
        kinds = rng.choice([DIVERGED, BOUNDED, UNDECIDED, SOLVER_FAILED], len(edges) // 2,
                           p=[0.5, 0.2, 0.2, 0.1])

        def out(r, edges=edges, kinds=kinds):
            i = np.searchsorted(edges, r)
            return kinds[i // 2] if i % 2 else CONVERGED  # [e0, e1), [e2, e3), ...: not converging

        loop = _Loop(out, r_ncr)
        guess = rng.choice([None, rng.uniform(0, r_ncr)])
        res = search_ray(loop, D, tol=tol, r_guess=guess)
        assert _once(loop)
        # the certified bracket: r_lo converged, r_hi did not (or is r_ncr)
        if res.status in (OK, ORBIT_HEURISTIC, NOT_STAR):
            assert out(res.r_lo) == CONVERGED and res.r_hi - res.r_lo <= tol * res.r_hi
            assert res.r_hi == r_ncr or out(res.r_hi) in NOT_IN_DOMAIN
            assert res.r_lo in loop.radii and (res.r_hi == r_ncr or res.r_hi in loop.radii)
        plain = _Loop(out, r_ncr)
        if _fields(res) != pytest.approx(_fields(search_ray_plain(plain, tol)), nan_ok=True):
            differ += 1
            ran = set(loop.radii)
            lo = max([r for r in ran if out(r) == CONVERGED], default=0.0)
            hi = min([r for r in ran if out(r) in NOT_IN_DOMAIN], default=math.inf)
            implied = [(r, CONVERGED if r <= lo else "out") for r in plain.radii if r not in ran and
                       (r <= lo or r >= hi)]
            assert any(out(r) != CONVERGED if v == CONVERGED else out(r) not in NOT_IN_DOMAIN
                       for r, v in implied)
    assert 0 < differ < 300


def search_ray_plain(loop, tol):
    """:func:`_plain` on a :class:`_Loop` (its radii recorded), as a RayResult-like namespace."""
    lo, hi, status, und, bnd, decided = _plain(lambda r: loop.run(r * D)[0], loop.ncr.radius(D), tol)
    return SimpleNamespace(r_lo=lo, r_hi=hi, status=status, r_undecided=und, r_bounded=bnd,
                           decided_by=decided)


def test_real_rays_equal_the_plain_bisection():
    """mimo2x5, stuck actuator, both controllers: brackets, statuses and seen radii of the plain bisection."""
    plant = load_plant("mimo2x5")
    D = make_rays("sphere:6", plant.C, 0).D
    for c in ("fca", "standard"):
        loop = ClosedLoop(plant, "stuck", c)
        r_ncr = [loop.ncr.radius(d) for d in D]

        for d, rn in zip(D, r_ncr, strict=True):
            res = search_ray(loop, d, tol=1e-3)
            ref = _plain(lambda r, d=d, loop=loop: _classified(loop, r * d), rn, 1e-3)
            assert _fields(res) == pytest.approx(ref, nan_ok=True)
            again = search_ray(loop, d, tol=1e-3, r_guess=res.r_lo)
            assert _fields(again) == _fields(res) and again.n_bisect <= 2


def _classified(loop, x0):
    """Run ``x0`` with the search's retry and classification (doa.estimator.bisection._Runs)."""
    out, _ = loop.run(x0)
    if out == UNDECIDED:
        out, _ = loop.classify(band=False)
    if out == UNDECIDED:
        out, _ = loop.run(x0, 4 * loop.max_steps)
        if out == UNDECIDED:
            out, _ = loop.classify(band=True)
    return out


def test_an_estimate_started_from_guesses_has_the_same_rows(tmp_path):
    """Start ``estimate(guesses=...)`` from its own radii (what a sweep passes from its previous point).

    The brackets and statuses are the plain estimate's; two bisection runs a ray.
    """
    from doa.estimator.batch import EstimateConfig, estimate

    cfg = EstimateConfig(plant="mimo2x5", faults=("stuck",), rays="sphere:8", jobs=1,
                         out=str(tmp_path / "a.parquet"))
    a = estimate(cfg)
    keys = zip(a.fault, a.controller, a.ray.astype(int), strict=True)
    guesses = dict(zip(keys, zip(a.r_lo, a.r_ncr, strict=True), strict=True))
    b = estimate(EstimateConfig(**{**cfg.__dict__, "out": str(tmp_path / "b.parquet")}), guesses=guesses)
    cols = ["fault", "controller", "ray", "r_lo", "r_hi", "r_ncr", "status", "r_undecided", "r_bounded"]
    assert b[cols].equals(a[cols])
    finite = np.isfinite(a.r_ncr.to_numpy())  # (rays without an NCR bound double first: no guess used)
    assert finite.any() and (b.n_bisect.to_numpy()[finite] <= 2).all()
    assert b.n_sims.sum() < a.n_sims.sum()


# slow: the fast twin of [standard] is tests/estimator/test_bisection.py::
# test_admire_rays_equal_the_plain_bisection_with_and_without_guesses[fca] (the same search, other controller)
@pytest.mark.parametrize("c", ["fca", pytest.param("standard", marks=pytest.mark.slow)])
def test_admire_rays_equal_the_plain_bisection_with_and_without_guesses(c):
    """ADMIRE (stuck elevon; orbit tests and non-star rays occur): the plain bisection's result.

    Brackets, statuses and seen radii, and the same ``decided_by`` whatever the guess (on the ray's
    boundary or a few % off).
    """
    plant = load_plant("admire")
    D = make_rays("sphere:2", plant.C, 0).D
    loop = ClosedLoop(plant, "stuck", c)
    for d in D:
        rn = loop.ncr.radius(d)
        assert math.isfinite(rn)
        res = search_ray(loop, d, tol=1e-2)
        ref = _plain(lambda r, d=d, loop=loop: _classified(loop, r * d), rn, 1e-2)
        assert _fields(res) == pytest.approx(ref, nan_ok=True)
        for g in (0.9 * res.r_lo, 0.99 * res.r_lo, res.r_hi, 1.03 * res.r_hi):
            again = search_ray(loop, d, tol=1e-2, r_guess=g)
            assert _fields(again) == pytest.approx(ref, nan_ok=True)
            assert again.decided_by == res.decided_by
