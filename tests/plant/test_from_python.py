"""Plant-file data built in Python (doa.plant.from_python) against the same plant read from a file."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from doa.core.errors import PlantError
from doa.plant.files import read_plant_file
from doa.plant.from_python import data_hash, plain, state_space_data, system_matrices
from doa.plant.model import Plant, load_plant

# a plant file written in exactly the form state_space_data builds (every key it writes, in TOML)
PLANT_FILE = """
name = "pyfile"
description = "3 states, 2 virtual controls, 3 actuators"
sampling_time = 0.5
output_names = ["p", "q"]
actuator_names = ["left", "mid", "right"]
output_units = ["m", "m/s"]
[model]
kind = "discrete_state_space"
A = [[1.1, 0.2, 0.0], [0.0, 0.9, 0.1], [0.0, -0.1, 0.95]]
Bv = [[1.0, 0.0], [0.0, 1.0], [0.5, 0.25]]
C = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
state_names = ["a", "b", "c"]
[effectiveness]
kind = "constant"
B = [[1.0, 0.0, -1.0], [0.0, 1.0, 0.5]]
[limits]
lo = [-1.0, -1.0, -1.0]
hi = [1.0, 1.0, 1.0]
rate = [2.0, 2.0, 2.0]
[faults.none]
[faults.stuck]
stuck = [{ actuator = 2, position = 0.25 }]
[controller]
N = 6
Q = 2.0
"""
A = np.array([[1.1, 0.2, 0.0], [0.0, 0.9, 0.1], [0.0, -0.1, 0.95]])
BV = np.array([[1.0, 0.0], [0.0, 1.0], [0.5, 0.25]])
C = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
B = np.array([[1.0, 0.0, -1.0], [0.0, 1.0, 0.5]])
KW = dict(Ts=0.5, name="pyfile", description="3 states, 2 virtual controls, 3 actuators",
          faults={"none": {}, "stuck": {"stuck": [{"actuator": np.int64(2), "position": np.float64(0.25)}]}},
          controller={"N": 6, "Q": 2.0}, state_names=("a", "b", "c"), output_names=["p", "q"],
          actuator_names=["left", "mid", "right"], rate=2.0)


@pytest.fixture
def plant_file(tmp_path):
    f = tmp_path / "pyfile.toml"
    f.write_text(PLANT_FILE)
    return f


def test_state_space_data_is_the_plant_files_content(plant_file):
    """Matrices, scalar limits and numpy numbers give exactly the dictionary (and hash) the file holds."""
    data_file, _, _ = read_plant_file(plant_file)
    data_py = state_space_data(A, BV, C, B, -1.0, 1.0, **KW, units={"output_units": ["m", "m/s"],
                                                                     "actuator_units": None})
    assert data_py == data_file
    assert data_hash(data_py) == data_hash(data_file) and len(data_hash(data_py)) == 64
    # the hash follows the content: one entry of A, the order of a name list
    A2 = A.copy()
    A2[2, 2] = 0.9500000000000001
    assert data_hash(state_space_data(A2, BV, C, B, -1.0, 1.0, **KW)) != \
        data_hash(state_space_data(A, BV, C, B, -1.0, 1.0, **KW))
    swapped = dict(KW, output_names=["q", "p"])
    assert data_hash(state_space_data(A, BV, C, B, -1.0, 1.0, **swapped)) != \
        data_hash(state_space_data(A, BV, C, B, -1.0, 1.0, **KW))


def test_python_plant_equals_the_file_plant(plant_file):
    f = load_plant(plant_file)
    p = Plant.from_state_space(A, BV, C, B, -1.0, 1.0, **KW, output_units=["m", "m/s"])
    for attr in ("A", "Bv", "C", "B"):
        np.testing.assert_array_equal(getattr(p, attr), getattr(f, attr))
    np.testing.assert_array_equal(p.limits.lo, f.limits.lo)
    assert p.fault("stuck").stuck == f.fault("stuck").stuck == ((1, 0.25),)
    assert (p.state_names, p.output_names, p.actuator_names) == (f.state_names, f.output_names,
                                                                  f.actuator_names)
    assert p.content_hash == data_hash(read_plant_file(plant_file)[0])


def test_plain_turns_numpy_into_json_ready_python():
    out = plain({"a": np.arange(3.0), "b": (np.float32(0.5), np.int64(2)), "c": [np.eye(2)], "d": "x"})
    assert out == {"a": [0.0, 1.0, 2.0], "b": [0.5, 2], "c": [[[1.0, 0.0], [0.0, 1.0]]], "d": "x"}
    assert type(out["b"][1]) is int and type(out["b"][0]) is float and type(out["a"]) is list


def test_system_matrices_of_scipy_systems_match_the_file(plant_file):
    f = load_plant(plant_file)
    m = system_matrices(signal.StateSpace(A, BV, C, np.zeros((2, 2)), dt=0.5), None)
    assert m["Ts"] == 0.5 and m["continuous"] is False
    for key, want in (("A", f.A), ("Bv", f.Bv), ("C", f.C)):
        np.testing.assert_array_equal(m[key], want)
    # a continuous system needs Ts; from a transfer function the realisation is scipy's
    cont = system_matrices(signal.lti([1.0], [1.0, 2.0, 1.0]), 0.1)
    assert cont["continuous"] is True and cont["Ts"] == 0.1 and cont["A"].shape == (2, 2)
    with pytest.raises(PlantError, match="Ts: got none for a continuous-time system"):
        system_matrices(signal.StateSpace(A, BV, C, np.zeros((2, 2))), None)
    with pytest.raises(PlantError, match="Ts: got 0.4 for a discrete system with sampling time 0.5"):
        system_matrices(signal.StateSpace(A, BV, C, np.zeros((2, 2)), dt=0.5), 0.4)
    with pytest.raises(PlantError, match=r"feedthrough D with max \|D\| = 0.3"):
        system_matrices(signal.StateSpace(A, BV, C, np.array([[0.0, 0.3], [0.0, 0.0]]), dt=0.5), None)
    with pytest.raises(PlantError, match="got a ndarray, expected a python-control or scipy.signal"):
        system_matrices(A, 0.5)
