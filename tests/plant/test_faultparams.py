"""Fault parameters: one actuator's effectiveness, derived like the stuck actuator, and its validation."""

import numpy as np
import pytest

from doa import EstimateConfig, estimate
from doa.core.errors import JobError
from doa.plant.faultparams import FAULT_PARAMS, apply_fault_params, check_fault_params, derive_fault

ROW = ["ray", "r_lo", "r_hi", "r_ncr", "status", "n_sims", "n_steps", "n_bisect"]


def test_one_gain_is_replaced_and_the_others_are_kept(mimo):
    """``effectiveness`` replaces one gain (the named actuator's, or the fault's one weak actuator's)."""
    weak2 = mimo.fault("weak2")  # actuator 2 at 0.3
    f = derive_fault(weak2, effectiveness_actuator=4, effectiveness=0.5)
    np.testing.assert_array_equal(f.gains, [1.0, 0.3, 1.0, 0.5, 1.0])
    np.testing.assert_array_equal(f.B_eff(mimo.B), mimo.B @ np.diag([1.0, 0.3, 1.0, 0.5, 1.0]))
    alone = derive_fault(weak2, effectiveness=0.75)  # the fault's one weak actuator
    np.testing.assert_array_equal(alone.gains, [1.0, 0.75, 1.0, 1.0, 1.0])
    stuck = derive_fault(mimo.fault("stuck"), effectiveness_actuator=1, effectiveness=0.0)
    assert stuck.stuck == mimo.fault("stuck").stuck and stuck.lost_mask.tolist() == [True] + [False] * 4
    back = derive_fault(weak2, effectiveness=1.0)  # gain 1: the healthy actuator, B itself
    assert back.nominal_effectiveness and back.B_eff(mimo.B) is mimo.B


@pytest.mark.parametrize("fault", ["none", "weak"])
def test_a_gain_alone_needs_one_weak_actuator(mimo, fault):
    """Without an actuator, a gain needs a fault with exactly one actuator below 1."""
    with pytest.raises(JobError, match=f"fault '{fault}' has {0 if fault == 'none' else 5}"):
        derive_fault(mimo.fault(fault), effectiveness=0.5)


@pytest.mark.parametrize("params, match", [
    ({"effectiveness": 1.5}, r"effectiveness: got 1.5, expected an effectiveness gain in \[0, 1\]"),
    ({"effectiveness": -0.1}, r"effectiveness: got -0.1, expected an effectiveness gain in \[0, 1\]"),
    ({"effectiveness": "half"}, "effectiveness: got 'half', expected a finite number"),
    ({"effectiveness": True}, "effectiveness: got True, expected a finite number"),
    ({"effectiveness": float("nan")}, "effectiveness: got nan, expected a finite number"),
    ({"effectiveness_actuator": 0, "effectiveness": 0.5},
     r"effectiveness_actuator: got 0, expected an actuator index in 1..5"),
    ({"effectiveness_actuator": 2.0, "effectiveness": 0.5}, "effectiveness_actuator: got 2.0"),
    ({"effectiveness_actuator": 2}, "effectiveness_actuator: got 2 without effectiveness, expected both"),
    ({"gain": 0.5}, "unknown fault parameter.*valid: stuck_actuator, stuck_position, limit_scale, "
                    "effectiveness_actuator, effectiveness"),
])
def test_bad_effectiveness_parameters_are_one_line_errors(params, match):
    """Each bad value is one line naming the field, the value and what was expected."""
    with pytest.raises(JobError, match=match) as exc:
        check_fault_params(params, 5)
    assert "\n" not in str(exc.value)


def test_every_fault_parameter_is_documented_in_the_module_docstring():
    """The module docstring's table has a row for every fault parameter."""
    import doa.plant.faultparams as fp

    assert all(f"\n{name} " in fp.__doc__ for name in FAULT_PARAMS)


# slow: the fast twin is tests/sweep/test_sweeps.py::
# test_gain_one_is_the_nominal_fault_and_a_gain_is_the_plant_files_fault (a derived gain gives the
# plant file's fault's rows) with tests/plant/test_faultparams.py::
# test_one_gain_is_replaced_and_the_others_are_kept
@pytest.mark.slow
def test_a_derived_gain_estimates_like_the_plant_files_fault(mimo, tmp_path):
    """Actuator 2 of ``none`` derived to 0.3 is the plant file's ``weak2``: the same rows, to the bit."""
    derived = apply_fault_params(mimo, {"effectiveness_actuator": 2, "effectiveness": 0.3}, ("none",))
    np.testing.assert_array_equal(derived.fault("none").gains, mimo.fault("weak2").gains)
    assert derived.content_hash != mimo.content_hash and derived.fault("stuck") is mimo.fault("stuck")
    base = dict(plant="mimo2x5", rays="grid:4", jobs=1)
    a = estimate(EstimateConfig(**base, faults=("none",), out=str(tmp_path / "a.parquet"),
                                fault_params={"effectiveness_actuator": 2, "effectiveness": 0.3}))
    b = estimate(EstimateConfig(**base, faults=("weak2",), out=str(tmp_path / "b.parquet")))
    assert a[ROW].equals(b[ROW])
    assert (a.status == "ok").all()
