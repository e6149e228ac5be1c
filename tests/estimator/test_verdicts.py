"""Every ray says what decided it, and ``ok`` means certified at both ends (issue 20, item 1).

The slow-mode plant: an anti-stable mode 1.2 (``|x1| < 2 / 0.2 = 10`` is null-controllable and, under the
MPC, converges) beside an uncontrollable stable mode at ``1 - 1e-6``.  Every state with ``|x1| < 10``
converges, so along ``d = (c, s)`` the true radius is ``10 / |c|``; the slow mode needs ~10^7 steps to
reach the terminal ellipsoid, so the band test (a heuristic) judges the runs bounded far below that radius.
Such a ray must not be ``ok``.
"""

from __future__ import annotations

import numpy as np
import pytest

from doa.core.outcomes import CERTIFIED_UPPER, LOWER_BY, UPPER_BY, decided_sides
from doa.estimator.bisection import search_ray
from doa.loop.closedloop import ClosedLoop
from doa.plant.model import load_plant

SLOW = """
name = "slow"
description = "anti-stable mode 1.2 beside an uncontrollable stable mode at 1 - 1e-6"
sampling_time = 1.0
output_names = ["y1", "y2"]
[model]
kind = "discrete_state_space"
A = [[1.2, 0.0], [0.0, 0.999999]]
Bv = [[1.0], [0.0]]
C = [[1.0, 0.0], [0.0, 1.0]]
[effectiveness]
B = [[1.0, 1.0]]
[limits]
lo = [-1.0, -1.0]
hi = [1.0, 1.0]
[faults.none]
[controller]
N = 10
Q = 1.0
R_v = 1.0
R_u = 1.0
"""


@pytest.fixture(scope="module")
def slow_plant(tmp_path_factory):
    path = tmp_path_factory.mktemp("slow") / "slow.toml"
    path.write_text(SLOW)
    return load_plant(str(path))


def true_radius(d: np.ndarray) -> float:
    """``|x1| < 10`` converges (the NCR of the mode 1.2 with |v| <= 2), the slow mode always does."""
    return 10 / abs(d[0]) if d[0] != 0 else np.inf


def check_sound(res, d: np.ndarray) -> None:
    lower, upper = decided_sides(res.decided_by)
    assert lower in LOWER_BY and upper in UPPER_BY
    if res.status == "ok":  # certified at both ends: the true radius lies in the bracket
        assert lower == "terminal_set" and upper in CERTIFIED_UPPER
        assert res.r_lo <= true_radius(d) * (1 + 1e-9) and res.r_hi >= true_radius(d) * (1 - 1e-9)
    assert res.r_lo <= true_radius(d) * (1 + 1e-9)  # r_lo is always certified


def test_slow_mode_is_not_ok_along_the_diagonal(slow_plant):
    """The issue's ray (1, 1)/sqrt 2 (true radius 14.1): the band test ends it, labelled, never ``ok``."""
    loop = ClosedLoop(slow_plant, "none", "standard", max_steps=200)
    d = np.array([1.0, 1.0]) / np.sqrt(2)
    res = search_ray(loop, d, tol=1e-2)
    assert res.status == "orbit_heuristic" and res.decided_by == "terminal_set/band_test"
    assert res.r_hi < true_radius(d) / 100  # the heuristic bracket is far below the truth ...
    check_sound(res, d)  # ... and says so
    axis = search_ray(loop, np.array([1.0, 0.0]), tol=1e-2)  # along x1 alone the NCR bound is the truth
    assert axis.status == "ok" and axis.decided_by == "terminal_set/ncr_bound"
    check_sound(axis, np.array([1.0, 0.0]))


@pytest.mark.slow
def test_slow_mode_no_ok_row_below_the_true_radius_along_any_direction(slow_plant):
    """Sixteen directions around the half circle, the default budget and tolerance."""
    loop = ClosedLoop(slow_plant, "none", "standard")
    for th in np.linspace(0, np.pi, 16, endpoint=False):
        d = np.array([np.cos(th), np.sin(th)])
        check_sound(search_ray(loop, d), d)


def test_ok_rows_of_an_estimate_are_certified_at_both_ends():
    """mimo2x5 (stuck, grid:8): every row names known verdicts; ok rows are terminal_set / ncr_*."""
    from doa import EstimateConfig, estimate

    df = estimate(EstimateConfig(plant="mimo2x5", faults=("stuck",), controllers=("fca", "standard"),
                                 rays="grid:8", tol=0.05, jobs=1, out=None))
    sides = df.decided_by.map(decided_sides)
    assert sides.map(lambda s: s[0] in LOWER_BY and s[1] in UPPER_BY).all()
    ok = df.status == "ok"
    assert ok.any() and sides[ok].map(lambda s: s[0] == "terminal_set" and s[1] in CERTIFIED_UPPER).all()


def scaled(plant, s: float):
    """Return the same plant with its states in other units, ``x' = s x`` (outputs, and so the MPC,
    unchanged)."""
    from doa.plant.model import Plant

    faults = {"stuck": {"stuck": [{"actuator": 2, "position": 0.5}]}}  # mimo2x5's own stuck fault
    lim = plant.limits
    return Plant.from_state_space(plant.A, s * plant.Bv, plant.C / s, plant.B, lim.lo, lim.hi,
                                  Ts=plant.Ts, name=f"{plant.name}-x{s:g}", faults=faults,
                                  controller={"N": plant.defaults.N})


def test_offset_verdict_does_not_depend_on_the_state_units(mimo):
    """The unconstrained MPC + qp allocator settles at a tiny offset under a stuck actuator (WLS residual).

    Written in states 1e4 times larger, its offset is 1e4 times larger in state units (above the old
    absolute OFFSET_TOL of 1e-6), but the same fraction of the free region: the verdict (convergence to
    x_eq) and the radius along corresponding directions are the same.
    """
    from doa.controllers.protocols import OFFSET_TOL, near_origin_law, relative_offset

    rel, x_eq, radii = [], [], []
    for s in (1.0, 1e4):
        plant = scaled(mimo, s)
        loop = ClosedLoop(plant, "stuck", "unconstrained")  # raised FaultError for s = 1e4 before
        law = near_origin_law(loop.ctl)
        rel.append(relative_offset(law.x_eq, *loop.ctl.free_region()))
        x_eq.append(np.abs(law.x_eq).max())
        d = np.ones(plant.n) / np.sqrt(plant.n)
        radii.append(search_ray(loop, d, tol=1e-3).r_lo / s)
    assert 0 < rel[0] < OFFSET_TOL and rel[1] == pytest.approx(rel[0], rel=1e-6)
    assert x_eq[1] > 1e-6 and x_eq[1] == pytest.approx(1e4 * x_eq[0], rel=1e-6)
    assert radii[1] == pytest.approx(radii[0], rel=2e-3)


@pytest.mark.slow  # fast: test_bisection.py's guesses on interval rays, ADMIRE rays and holes
def test_slow_mode_rays_do_not_depend_on_the_guess(slow_plant):
    """A guess (a sweep's previous point) changes only the runs: the same band-test bracket and verdict."""
    loop = ClosedLoop(slow_plant, "none", "standard", max_steps=200)
    for d in (np.array([1.0, 1.0]) / np.sqrt(2), np.array([1.0, 0.0]), np.array([0.6, -0.8])):
        res = search_ray(loop, d, tol=1e-2)
        for g in (0.5 * res.r_lo, 0.97 * res.r_lo, res.r_lo, 1.05 * res.r_hi, 3.0 * res.r_hi):
            again = search_ray(loop, d, tol=1e-2, r_guess=g)
            assert (again.r_lo, again.r_hi, again.status, again.decided_by) == \
                (res.r_lo, res.r_hi, res.status, res.decided_by)
            check_sound(again, d)
