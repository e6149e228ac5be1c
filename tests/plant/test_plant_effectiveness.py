"""Loss of effectiveness: every k = 0.5 on mimo2x5 gives exactly the v of the box [-0.5, 0.5]^5.

So FCA-MPC's feasible region and standard MPC's attainable set under fault `weak` are those of `tighter`.
"""

from __future__ import annotations

import numpy as np
import pytest

from doa.controllers import make_controller
from doa.controllers.allocation import attainable_vertices, pseudo_inverse
from doa.plant.model import load_plant

MIMO = load_plant("mimo2x5")


def _sorted(v: np.ndarray) -> np.ndarray:
    return v[np.lexsort(np.round(v, 9).T[::-1])]


def test_fca_feasible_region_with_half_effectiveness_is_the_half_box_region():
    weak = make_controller("fca", MIMO, MIMO.fault("weak")).region.vertices()
    half_box = make_controller("fca", MIMO, MIMO.fault("tighter")).region.vertices()
    assert weak.shape == half_box.shape
    np.testing.assert_allclose(_sorted(weak), _sorted(half_box), rtol=0, atol=1e-12)
    # and both against the region computed from first principles: {v : |pinv(B) v|_inf <= 0.5}
    F = pseudo_inverse(MIMO.B)
    for v in weak:
        assert np.max(np.abs(F @ v)) == pytest.approx(0.5, abs=1e-12)


def test_standard_attainable_set_with_half_effectiveness_is_the_half_box_set():
    weak = make_controller("standard", MIMO, MIMO.fault("weak"))
    half_box = make_controller("standard", MIMO, MIMO.fault("tighter"))
    rng = np.random.default_rng(0)
    for c in [*np.eye(2), *rng.normal(size=(20, 2))]:
        lo_w, hi_w = weak.v_range(c)
        lo_t, hi_t = half_box.v_range(c)
        exact = 0.5 * np.abs(c @ MIMO.B).sum()  # support of B [-0.5, 0.5]^5 in direction c
        assert hi_w == pytest.approx(exact, rel=1e-12) and -lo_w == pytest.approx(exact, rel=1e-12)
        assert hi_t == pytest.approx(exact, rel=1e-12) and -lo_t == pytest.approx(exact, rel=1e-12)
    healthy = np.ones(5, dtype=bool)
    np.testing.assert_allclose(
        _sorted(attainable_vertices(MIMO.fault("weak").B_eff(MIMO.B), -np.ones(5), np.ones(5), healthy, 0.0)),
        _sorted(attainable_vertices(MIMO.B, -0.5 * np.ones(5), 0.5 * np.ones(5), healthy, 0.0)), atol=1e-12)


def test_fca_domain_with_half_effectiveness_equals_the_half_box_domain(tmp_path):
    """The same closed loop in v: the bisection brackets agree to the tolerance, ray by ray."""
    from doa.estimator.batch import EstimateConfig, estimate

    df = estimate(EstimateConfig(plant="mimo2x5", faults=("weak", "tighter"), controllers=("fca",),
                                 rays="grid:4", tol=1e-3, jobs=1, out=str(tmp_path / "w.parquet")))
    w = df[df.fault == "weak"].sort_values("ray")
    t = df[df.fault == "tighter"].sort_values("ray")
    assert (w.status == "ok").all() and (t.status == "ok").all()
    np.testing.assert_allclose(w.r_ncr.to_numpy(), t.r_ncr.to_numpy(), rtol=1e-9)
    np.testing.assert_allclose(w.r_lo.to_numpy(), t.r_lo.to_numpy(), rtol=2e-3)


def test_weak_actuator_shrinks_the_attainable_set_along_its_column():
    """k2 = 0.3: the support in any direction c drops by exactly 0.7 |c'b_2| (zonotope support)."""
    nominal = make_controller("standard", MIMO, MIMO.fault("none"))
    weak2 = make_controller("standard", MIMO, MIMO.fault("weak2"))
    for c in np.random.default_rng(1).normal(size=(10, 2)):
        drop = nominal.v_range(c)[1] - weak2.v_range(c)[1]
        assert drop == pytest.approx(0.7 * abs(c @ MIMO.B[:, 1]), rel=1e-9, abs=1e-12)
