"""The plant step against the plant equation, and an additive fault term reaching every caller through it."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from doa.controllers import make_controller
from doa.core.errors import FaultError
from doa.core.outcomes import CONVERGED, NO_EQUILIBRIUM
from doa.loop.closedloop import ClosedLoop
from doa.plant.actuators import ActuatorCondition
from doa.plant.step import PlantStep
from doa.simulation.runs import SimulationSpec, simulate


def test_the_step_is_the_plant_equation(mimo):
    """``next``, ``fused``, ``virtual``/``advance``, ``v_range`` against ``A x + B_v B diag(k) u`` by hand."""
    rng = np.random.default_rng(1)
    for name, cond in mimo.faults.items():
        ps = PlantStep.of(mimo, cond)
        k = np.ones(mimo.m) if cond.effectiveness is None else np.asarray(cond.effectiveness)
        Bk = mimo.B @ np.diag(k)
        lo, hi = cond.lo.copy(), cond.hi.copy()
        for i, p in cond.stuck:
            lo[i] = hi[i] = p
        np.testing.assert_array_equal(ps.lo, lo)
        np.testing.assert_array_equal(ps.hi, hi)
        assert ps.a is None and ps.v_a is None  # no fault kind adds a constant yet
        for _ in range(5):
            x, u = rng.normal(size=mimo.n), rng.uniform(-2, 2, size=mimo.m)
            want = mimo.A @ x + mimo.Bv @ (Bk @ u)
            np.testing.assert_allclose(ps.next(x, u), want, rtol=1e-13, atol=1e-13)
            np.testing.assert_allclose(ps.advance(x, ps.virtual(x, u)), want, rtol=1e-13, atol=1e-13)
            np.testing.assert_array_equal(ps.clip(u), np.clip(u, lo, hi))
            Ux, u0 = rng.normal(size=(mimo.m, mimo.n)), rng.normal(size=mimo.m)
            M, c = ps.fused(Ux, u0)
            np.testing.assert_allclose(M @ x + c, ps.next(x, Ux @ x + u0), rtol=1e-12, atol=1e-12)
            w = rng.normal(size=mimo.n)
            np.testing.assert_allclose(ps.next(x, u, w), want + w, rtol=1e-13, atol=1e-13)
        corners = np.array(list(itertools.product(*zip(lo, hi, strict=True))))  # 2^5 box corners
        for c in rng.normal(size=(10, mimo.d)):
            vals = corners @ (Bk.T @ c)
            assert ps.v_range(c) == pytest.approx((vals.min(), vals.max()), rel=1e-12, abs=1e-12), name


@dataclasses.dataclass(frozen=True, eq=False)
class Biased(ActuatorCondition):
    """A condition whose healthy actuators add a constant bias ``b`` to what they are commanded."""

    bias: np.ndarray | None = None

    def v_offset(self, B):
        """Return ``B_eff[:, h] b[h]``: the bias of the healthy actuators in virtual control."""
        h = self.healthy
        return None if self.bias is None else self.B_eff(B)[:, h] @ self.bias[h]


def _biased_plant(mimo):
    """mimo2x5 with a fault ``biased``: actuator 1 reads 0.05 more than commanded, actuator 4 0.03 less."""
    bias = np.zeros(mimo.m)
    bias[0], bias[3] = 0.05, -0.03
    none = mimo.fault("none")
    cond = Biased(**{f.name: getattr(none, f.name) for f in dataclasses.fields(none)}, bias=bias)
    cond = cond.replace(name="biased", description="a bias")
    return dataclasses.replace(mimo, faults={**mimo.faults, "biased": cond}), cond, bias


def test_an_offset_of_the_condition_reaches_every_caller(mimo):
    """One question of the condition (``v_offset``) moves the plant, the allocation, the laws and the NCR.

    Checked against the plant equation written by hand: ``x+ = A x + B_v B (u + b)``.
    """
    plant, cond, bias = _biased_plant(mimo)
    ps = PlantStep.of(plant, cond)
    x, u = np.linspace(-1, 1, plant.n), np.linspace(-0.5, 0.5, plant.m)
    np.testing.assert_allclose(ps.next(x, u), plant.A @ x + plant.Bv @ (plant.B @ (u + bias)), atol=1e-13)
    np.testing.assert_allclose(cond.v_st(plant.B), plant.B @ bias, atol=1e-15)  # nothing stuck: the bias
    c = np.array([1.0, -2.0])
    base = PlantStep.of(plant, plant.fault("none")).v_range(c)
    assert ps.v_range(c) == pytest.approx(np.add(base, c @ plant.B @ bias), abs=1e-12)
    # both MPCs and the allocator compensate it: the origin stays their equilibrium, and away from the
    # limits the biased loop is the unbiased one (what the actuators produce is the same v)
    x0 = 0.05 * np.ones(plant.n)
    for name in ("fca", "standard"):
        ctl = make_controller(name, plant, cond)
        assert np.abs(ctl.a_cl).max() < 1e-12, name
        rec = simulate(SimulationSpec(plant, name, "biased", x0, 300))
        ref = simulate(SimulationSpec(plant, name, "none", x0, 300))
        assert np.abs(rec.attrs["x_final"]).max() < 1e-4 * np.abs(x0).max(), name
        np.testing.assert_allclose(rec.attrs["x_final"], ref.attrs["x_final"], atol=1e-12)
        v = rec[[f"v_{i}" for i in range(plant.d)]].to_numpy()
        u = rec[[f"u_{i}" for i in range(plant.m)]].to_numpy()
        np.testing.assert_allclose(v, (u + bias) @ plant.B.T, atol=1e-13)  # the record's v has the bias
        loop = ClosedLoop(plant, "biased", name)
        assert loop.run(0.05 * np.ones(plant.n))[0] == CONVERGED
    # a design that ignores it sees the state pushed off the origin
    late = ClosedLoop(plant, "biased", "fca", believed="none")
    assert late.status == NO_EQUILIBRIUM
    with pytest.raises(FaultError, match="does not have the origin as an equilibrium"):
        ClosedLoop(plant, "biased", "unconstrained")  # the wls allocator does not know the bias
