"""Rate limits (eq. 9) in the estimator's closed loop: static equivalence, certificates, inputs."""

import dataclasses

import numpy as np
import pytest

from doa import EstimateConfig
from doa.core.errors import DoaError
from doa.estimator.batch import prepare
from doa.estimator.bisection import CONVERGED, search_ray
from doa.estimator.rays import make_rays
from doa.loop.closedloop import ClosedLoop
from doa.plant.model import load_plant

from ..loop.test_belief import certified_states, follows_linear_law


@pytest.fixture(scope="module")
def admire():
    """Load the ADMIRE plant (rate limits in its file)."""
    return load_plant("admire")


def _with_rates(plant, rate):
    faults = {k: f.replace(rate=np.full(plant.m, rate)) for k, f in plant.faults.items()}
    return dataclasses.replace(plant, faults=faults)


# the stuck cases run in the slow set: [fca-none] and [standard-none] check the same equality
# slow: the fast twin of [standard-none] is tests/controllers/test_rates.py::
# test_huge_rate_limits_equal_the_static_loop[fca-none] (the same rate clip on the same plant and limits)
@pytest.mark.parametrize("controller, fault", [("fca", "none"),
                                               pytest.param("fca", "stuck", marks=pytest.mark.slow),
                                               pytest.param("standard", "none", marks=pytest.mark.slow),
                                               pytest.param("standard", "stuck", marks=pytest.mark.slow)])
def test_huge_rate_limits_equal_the_static_loop(admire, fault, controller):
    """Rates that never bind: every ray search is the static step-by-step loop's, counters included."""
    huge = _with_rates(admire, 1e9)
    rated = ClosedLoop(huge, fault, controller, rates=True)
    static = ClosedLoop(admire, fault, controller)
    static.fused = None  # the step-by-step reference, as the rate-limited loop runs
    for d in make_rays("grid:6", admire.C, 0, (0, 1), None).D:
        a, b = search_ray(rated, d), search_ray(static, d)
        assert (a.r_lo, a.r_hi, a.r_ncr, a.status, a.n_sims, a.n_steps) == \
            (b.r_lo, b.r_hi, b.r_ncr, b.status, b.n_sims, b.n_steps)


# the tighter limits run in the slow set: [fca-none] and [standard-none] check the same with the plant's own
# limits (slow: the fast twins are tests/controllers/test_rates.py::
# test_rate_certified_states_never_hit_a_rate_limit[fca-none] and [standard-none])
@pytest.mark.parametrize("controller, fault", [("fca", "none"),
                                               pytest.param("fca", "tighter", marks=pytest.mark.slow),
                                               ("standard", "none"),
                                               pytest.param("standard", "tighter", marks=pytest.mark.slow)])
def test_rate_certified_states_never_hit_a_rate_limit(admire, fault, controller):
    """The terminal set with the rate rows |Ku (A_cl - I) x| <= r T is valid under rate limits.

    From a certified state (actuators at rest, first move within r T of them) the rate-limited loop is
    the linear law and never clips.
    """
    loop = ClosedLoop(admire, fault, controller, rates=True)
    u_rest = admire.fault(fault).origin_command()
    xs = certified_states(loop, np.random.default_rng(2), scales=np.geomspace(1e-3, 10, 30),
                          rate_ok=lambda x: loop.lcert.rate_ok(x, u_rest))
    assert len(xs) > 10
    for x0 in xs[::3]:
        assert loop.run_steps(x0)[0] == CONVERGED
        err, clip = follows_linear_law(admire, loop, controller, fault, None, x0, enforce_rates=True)
        assert err < 1e-8 and clip < 1e-9


def test_rate_rows_are_needed(admire):
    """Without them the static terminal set accepts states whose first moves break the rate limits."""
    loop = ClosedLoop(admire, "none", "standard", rates=True)
    static = ClosedLoop(admire, "none", "standard")
    rng = np.random.default_rng(3)
    xs = certified_states(static, rng, scales=np.geomspace(1e-2, 10, 30))
    refused = [x for x in xs if not (loop.cert.in_free(x) and loop.lcert.rate_ok(x, np.zeros(admire.m)))]
    assert refused
    _, clip = follows_linear_law(admire, loop, "standard", "none", None, refused[-1], enforce_rates=True)
    assert clip > 1e-6


def test_rates_with_a_wrong_belief_and_a_delay_run(admire):
    """Rates, a wrong belief and a delay together: step-by-step loop, a certified bracket."""
    loop = ClosedLoop(admire, "tighter", "fca", believed="none", detection_delay=2, rates=True)
    assert loop.status is None and loop.fused is None
    d = make_rays("grid:4", admire.C, 0, (0, 1), None).D[1]
    res = search_ray(loop, d)
    assert res.status == "ok" and 0 < res.r_lo <= res.r_ncr


def test_rates_need_rate_limits(mimo):
    """Check: rates on a plant without rate limits is a one-line error; with them it enters the hash."""
    with pytest.raises(DoaError, match="rates: fault 'none' of plant 'mimo2x5' has no rate limits"):
        ClosedLoop(mimo, "none", "fca", rates=True)
    with pytest.raises(DoaError, match="no rate limits"):
        prepare(EstimateConfig(plant="mimo2x5", faults=("none",), rays="grid:4", rates=True))
    rec = prepare(EstimateConfig(plant="admire", faults=("none",), rays="grid:4", rates=True)).record
    assert rec["rates"] is True
