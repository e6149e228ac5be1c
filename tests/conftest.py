"""Shared fixtures: plants by name and small plant files written to a temporary folder."""

from __future__ import annotations

from pathlib import Path

import pytest

from doa.plant.model import load_plant

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def mimo():
    """The mimo2x5 plant of Example 3."""
    return load_plant("mimo2x5")


SCALAR_PLANT = """
name = "scalar"
description = "x+ = {lam} x + v, v = u1 + u2 + u3: one anti-stable mode, three actuators"
sampling_time = 1.0
output_names = ["y"]
[model]
kind = "discrete_state_space"
A = [[{lam}]]
Bv = [[1.0]]
C = [[1.0]]
[effectiveness]
B = [[1.0, 1.0, 1.0]]
[limits]
lo = [-1.0, -1.0, -1.0]
hi = [1.0, 1.0, 1.0]
[faults.none]
[faults.stuck]
stuck = [{{ actuator = 3, position = 0.5 }}]
[controller]
N = {N}
Q = {Q}
R_v = 1.0
R_u = 1.0
"""


@pytest.fixture
def scalar_plant_file(tmp_path):
    """Write the scalar anti-stable plant (λ, horizon and output weight chosen by the test)."""

    def make(lam=1.5, N=5, Q=1000.0):
        p = tmp_path / "scalar.toml"
        p.write_text(SCALAR_PLANT.format(lam=lam, N=N, Q=Q))
        return p

    return make


# Example 1 (jobs/example1-admire.toml) compressed from 75 s to 3 s: its events and segments moved to match
EXAMPLE1_IN_3S = [
    ("t_s = 25.0", "t_s = 1.0"),
    ("t_s = 30.0", "t_s = 1.5"),
    ("t_s = 50.0", "t_s = 2.0"),
    ("t_s = 60.0", "t_s = 2.5"),
    ("from_s = 25.0", "from_s = 1.0"),
    ("to_s = 25.0", "to_s = 1.0"),
    ("from_s = 50.0", "from_s = 2.0"),
    ("to_s = 50.0", "to_s = 2.0"),
    ("to_s = 75.0", "to_s = 3.0"),
]
