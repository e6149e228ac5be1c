"""The registry carries what a controller is: one module and one ``@register`` line make it first-class.

A throwaway controller (saturated proportional feedback ``v = sat(-g x)``) is registered for the duration of a
test and used as the package's own controllers are: resolved by name and by ``all``, labelled and coloured
in figures, ordered by its ray cost, estimated, swept over its own parameter.  On the scalar plant
``x+ = λ x + v`` with ``|v| <= 3`` its domain of attraction is known in closed form: every ``|x| < 3/(λ-1)``
converges whenever ``|λ - g| < 1`` (saturated, ``x`` shrinks below the null-controllable radius; unsaturated,
``x+ = (λ-g) x``), and no ``|x| > 3/(λ-1)`` does (no admissible ``v`` brings it back).
"""

from __future__ import annotations

import numpy as np
import pytest

from doa.controllers import (
    COLORS,
    LABELS,
    RAY_COST,
    Move,
    controller_info,
    estimable_controllers,
    register,
    resolve_controllers,
    unregister,
)
from doa.controllers.protocols import attainable_range

NAME = "test-saturated-gain"
LAM = 1.5
R_TRUE = 3.0 / (LAM - 1.0)  # the scalar plant's v in [-3, 3] (three actuators in [-1, 1])


class SaturatedGain:
    """``v = sat(-g x)`` over the attainable virtual controls, allocated by the pseudo-inverse (n = d = 1)."""

    estimable = True

    def __init__(self, plant, fault, gain: float = 1.0):
        self.B = fault.B_eff(plant.B)
        self.lo, self.hi = fault.pinned()
        self.gain = float(gain)
        self.vmin, self.vmax = attainable_range(self.B, self.lo, self.hi, 0.0, np.ones(1))
        self.A_cl = plant.A - self.gain * plant.Bv
        self.a_cl = np.zeros(plant.n)

    def v_range(self, c):
        return attainable_range(self.B, self.lo, self.hi, 0.0, c)

    def free_region(self):
        return -self.gain * np.eye(1), np.array([self.vmin]), np.array([self.vmax])

    def step(self, x, u_prev=None, ref=None):
        v = np.clip(-self.gain * np.asarray(x, dtype=float), self.vmin, self.vmax)
        u = np.clip(np.linalg.pinv(self.B) @ v, self.lo, self.hi)
        return Move(v, u, "solved")


@pytest.fixture
def throwaway():
    """Register the throwaway controller (one line) and remove it afterwards."""
    register(NAME, label="saturated gain", color="tab:olive", ray_cost=3.0,
             sweep={"gain": float})(SaturatedGain)
    yield NAME
    unregister(NAME)


def test_a_registered_controller_is_first_class(throwaway):
    from doa.figures.domain import COLORS as FIGURE_COLORS
    from doa.figures.domain import LABELS as FIGURE_LABELS
    from doa.sweep.points import column_types, controller_params, sweep_param_names

    assert NAME in estimable_controllers()
    assert resolve_controllers([NAME]) == (NAME,) and NAME in resolve_controllers(["all"])
    assert LABELS[NAME] == FIGURE_LABELS[NAME] == "saturated gain"
    assert COLORS[NAME] == FIGURE_COLORS[NAME] == "tab:olive"
    assert RAY_COST[NAME] == 3.0 and controller_info(NAME).cls is SaturatedGain
    assert controller_params()["gain"] == (NAME,) and "gain" in sweep_param_names()
    assert str(column_types()["gain"]) == "double"
    unregister(NAME)
    assert NAME not in LABELS and NAME not in estimable_controllers()  # the tables are live views


def test_the_registry_refuses_a_sweep_parameter_the_class_does_not_take():
    with pytest.raises(TypeError, match="'horizon' is not an argument of SaturatedGain"):
        register(NAME, sweep={"horizon": int})(SaturatedGain)
    with pytest.raises(TypeError, match="'N' is <class 'float'> here but <class 'int'> for"):
        register(NAME, sweep={"N": float})(type("WithN", (SaturatedGain,), {"__init__": lambda self, plant,
                                                                             fault, N=1: None}))
    assert NAME not in LABELS


def test_the_costliest_controller_goes_first(throwaway, scalar_plant_file, tmp_path):
    from doa.estimator.config import EstimateConfig, resolve

    dirs = tmp_path / "dirs.csv"
    dirs.write_text("1\n-1\n")
    est = resolve(EstimateConfig(plant=str(scalar_plant_file(lam=LAM)), faults=("none",),
                                 controllers=("fca", "standard", NAME), rays="file", directions=str(dirs),
                                 jobs=1, out=str(tmp_path / "o.parquet")))
    assert est.by_cost() == (NAME, "standard", "fca")  # 3.0, 2.6, 1.0 as registered
    assert est.cost(NAME) == 3.0


def test_a_throwaway_controller_is_estimated_and_swept_against_its_exact_domain(throwaway, scalar_plant_file,
                                                                                  tmp_path):
    from doa.estimator.config import EstimateConfig
    from doa.sweep.sweeps import Sweep, read_sweep, run_sweep

    dirs = tmp_path / "dirs.csv"
    dirs.write_text("1\n-1\n")
    base = EstimateConfig(plant=str(scalar_plant_file(lam=LAM)), faults=("none",), controllers=(NAME,),
                          rays="file", directions=str(dirs), tol=1e-3, jobs=1,
                          out=str(tmp_path / "s.parquet"))
    df = run_sweep(Sweep(base, ("gain",), ({"gain": 1.0}, {"gain": 1.4})))
    assert len(df) == 2 * 2 and set(df.controller) == {NAME} and sorted(set(df.gain)) == [1.0, 1.4]
    assert (df.status == "ok").all()
    assert (df.r_lo <= R_TRUE).all() and (df.r_hi >= R_TRUE).all()  # the bracket holds the exact radius
    assert (df.r_lo >= R_TRUE * (1 - 1e-3)).all()  # ... within the tolerance
    assert np.allclose(df.r_ncr, R_TRUE)
    assert read_sweep(df.attrs["path"]).attrs["sweep_params"] == ["gain"]
