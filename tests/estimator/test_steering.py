"""The boundary model that picks the search's radii: the same bracket as the plain bisection, fewer runs.

Truth here is the plain bisection of ``[0, r_ncr]`` (tests/estimator/test_bisection.py's ``_plain``) and the
model's own algebra: runs whose step counts follow ``T = a - ln|R - r| / ln λ`` exactly give ``R`` exactly.
"""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from doa.estimator.bisection import CONVERGED, DIVERGED, OK, STAR_CHECK, path_end, path_length, search_ray
from doa.estimator.steering import next_radius, predict, steps_per_e_fold
from tests.estimator.test_bisection import _fields, _interval, _plain

D = np.array([1.0, 0.0])
LAM = 1.07  # the unstable eigenvalue of the fake plant (mimo2x5's largest is 1.07)


class _TimedLoop:
    """Converges below ``R``; each run takes the steps of the boundary model (``steps(r)``)."""

    max_steps = 10**6

    def __init__(self, R, r_ncr, steps, whole=True):
        self.R, self.steps, self.whole = R, steps, whole
        self.ncr = SimpleNamespace(radius=lambda d: r_ncr)
        self.plant = SimpleNamespace(A=np.diag([LAM, 0.5]))
        self.radii = []

    def run(self, x0, budget=None):
        r = float(np.linalg.norm(x0))
        self.radii.append(r)
        t = self.steps(r)
        return (CONVERGED if r < self.R else DIVERGED), (int(round(t)) if self.whole else t)

    def classify(self, band=True):
        raise AssertionError("every run is certain")


def _model_steps(R, a_below=20.0, a_above=5.0):
    b = 1 / math.log(LAM)
    return lambda r: max(1.0, (a_below if r < R else a_above) - b * math.log(abs(R - r) / R))


def test_the_slope_is_the_largest_unstable_eigenvalue():
    assert steps_per_e_fold(np.diag([1.07, -1.2, 0.3])) == pytest.approx(1 / math.log(1.2))
    assert steps_per_e_fold(np.array([[0.0, -1.05], [1.05, 0.0]])) == pytest.approx(1 / math.log(1.05))
    assert steps_per_e_fold(np.eye(3)) is None  # no unstable mode: no model
    assert steps_per_e_fold(np.diag([0.9, 0.5])) is None


def test_two_exact_runs_on_either_side_give_the_boundary():
    b, R = 1 / math.log(LAM), 3.7

    def T(r, a):
        return a - b * math.log(abs(R - r))

    conv = [(3.0, T(3.0, 40)), (3.5, T(3.5, 40))]
    div = [(3.9, T(3.9, 7)), (4.6, T(4.6, 7))]
    assert predict(conv, [], 0.0, 10.0, b) == pytest.approx(R, rel=1e-12)
    assert predict([], div, 0.0, 10.0, b) == pytest.approx(R, rel=1e-12)
    assert predict(conv, div, 0.0, 10.0, b) == pytest.approx(R, rel=1e-12)
    assert predict(conv, div, 3.8, 10.0, b) is None  # outside (lo, hi): no prediction
    flat = [(3.0, 12), (3.5, 13)]  # steps that do not grow say nothing
    assert predict(flat, [], 0.0, 10.0, b) is None


def test_next_radius_is_the_plain_bisections():
    """With nothing known the first radius is r_ncr / 2, and the count left is the plain count."""
    tol, r_ncr = 1e-4, 10.0
    assert next_radius(0.0, math.inf, r_ncr, tol) == (5.0, path_length(0.0, r_ncr, tol, 5.0))
    lo, hi = 5.0, 7.5  # 5 converged, 7.5 did not: the bisection's next radius is 6.25
    assert next_radius(lo, hi, r_ncr, tol) == (6.25, path_length(5.0, 7.5, tol, 6.25))
    lo, hi = path_end(0.0, r_ncr, tol, 3.3)
    assert next_radius(lo, hi, r_ncr, tol) == (None, 0)  # the final bracket is settled


@pytest.mark.parametrize("R", [0.37, 2.2, 5.01, 7.77, 9.9])
def test_exact_step_counts_settle_the_bracket_in_two_runs_once_the_model_can_tell(R):
    """Steps exactly on the model (not rounded): two runs on a side, then the final ends."""
    tol, r_ncr = 1e-4, 10.0
    loop = _TimedLoop(R, r_ncr, _model_steps(R), whole=False)
    res = search_ray(loop, D, tol=tol)
    assert _fields(res) == pytest.approx(_plain(_interval(R), r_ncr, tol), nan_ok=True)
    bracketing = loop.radii[:res.n_bisect]
    steps = _model_steps(R)

    def two_on_a_side(runs):  # two converging runs, or two diverging ones whose steps are not clamped to 1
        return sum(r < R for r in runs) >= 2 or sum(r >= R and steps(r) > 1 for r in runs) >= 2

    model_from = next(i for i in range(len(bracketing)) if two_on_a_side(bracketing[:i + 1]))
    assert len(bracketing) <= model_from + 1 + 2, [(r, r < R) for r in bracketing]


@pytest.mark.parametrize("R", [0.37, 2.2, 5.01, 7.77, 9.9])
def test_whole_step_counts_end_on_the_plain_bracket_with_fewer_runs(R):
    """Steps on the model, rounded to whole steps as a run counts them: the plain bracket, fewer runs.

    Measured when written: 11 / 20, 6 / 17, 10 / 16, 8 / 16 and 8 / 15 (bisection runs, steered / plain).
    """
    tol, r_ncr = 1e-4, 10.0
    loop = _TimedLoop(R, r_ncr, _model_steps(R))
    res = search_ray(loop, D, tol=tol)
    assert _fields(res) == pytest.approx(_plain(_interval(R), r_ncr, tol), nan_ok=True)
    plain = 1 + path_length(0.0, r_ncr, tol, R)  # the probe, then every radius of the bisection
    assert res.status == OK and res.n_sims == res.n_bisect + len(STAR_CHECK)
    assert res.n_bisect <= 0.7 * plain, (res.n_bisect, plain)


def test_steps_that_mislead_cost_at_most_twice_the_plain_runs():
    """Step counts unrelated to the boundary: still the plain bracket, at most twice the plain runs."""
    tol, r_ncr = 1e-4, 10.0
    rng = np.random.default_rng(7)
    for R in rng.uniform(0.05, 9.9, 40):
        noise = {}
        loop = _TimedLoop(R, r_ncr, lambda r, noise=noise: noise.setdefault(r, rng.integers(1, 400)))
        res = search_ray(loop, D, tol=tol)
        assert _fields(res) == pytest.approx(_plain(_interval(R), r_ncr, tol), nan_ok=True)
        plain = 1 + path_length(0.0, r_ncr, tol, R)
        assert res.n_bisect <= 2 * plain, (R, res.n_bisect, plain)
        assert len(set(loop.radii)) == len(loop.radii)  # each radius run once
