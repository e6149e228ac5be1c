"""The actuator condition against its definitions: eq. 9's instantaneous box, the pinned box of stuck
actuators, the effective ``B diag(k)`` and the virtual control of the stuck actuators (eq. 21)."""

from __future__ import annotations

import numpy as np

from doa.plant.actuators import ActuatorCondition, nominal_condition
from doa.plant.model import load_plant


def test_the_condition_answers_from_its_fields():
    plant = load_plant("mimo2x5")
    f = plant.fault("stuck")  # plants/mimo2x5.toml: actuator 2 stuck at 0.5
    assert isinstance(f, ActuatorCondition)
    lo, hi = f.pinned()
    assert lo[1] == hi[1] == 0.5 and np.array_equal(np.delete(lo, 1), np.delete(f.lo, 1))
    B = plant.B
    assert np.allclose(f.v_st(B), B[:, 1] * 0.5)  # eq. 21: B_eff[:, stuck] u_stuck
    k = np.linspace(0.2, 1.0, plant.m)
    weak = f.replace(effectiveness=k)
    assert np.allclose(weak.B_eff(B), B @ np.diag(k)) and np.allclose(weak.v_st(B), B[:, 1] * k[1] * 0.5)
    rate = np.full(plant.m, 2.0)
    moving = plant.fault("none").replace(rate=rate)
    u_prev = np.full(plant.m, 0.1)
    blo, bhi = moving.bounds(u_prev, Ts=0.05)  # eq. 9: max(lo, u - r Ts) <= u+ <= min(hi, u + r Ts)
    assert np.allclose(blo, np.maximum(moving.lo, u_prev - 0.1))
    assert np.allclose(bhi, np.minimum(moving.hi, u_prev + 0.1))
    assert np.array_equal(moving.bounds(u_prev, Ts=0.05, enforce_rates=False)[0], moving.lo)
    assert nominal_condition(plant) is plant.fault("none")
