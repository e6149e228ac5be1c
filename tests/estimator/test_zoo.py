"""Plants the estimator was never tuned on (tests/plants/*.toml).

Every row has r_lo > 0, a known status, and r_lo <= the true NCR radius, computed independently
(tests/ncr_oracle.py: ordered Schur form + LP).
"""

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from doa import EstimateConfig, estimate
from doa.cli.app import app
from doa.estimator.bisection import CONVERGED, RAY_STATUSES, ClosedLoop
from doa.plant.model import load_plant

from ..ncr_oracle import controller_set, n_step_radius

PLANTS = Path(__file__).parent.parent / "plants"
# plant, faults, kind of spectrum
ZOO = [
    # slow: the fast twins of di1 are tests/estimator/test_zoo.py::test_zoo_plant[di2-faults1-marginal]
    # (a double integrator) and [stable3-faults2-stable] (a stuck fault)
    pytest.param("di1", ("none", "stuck"), "marginal", marks=pytest.mark.slow),  # 1-D double integrator
    ("di2", ("none",), "marginal"),              # planar double integrator, three thrusters
    ("stable3", ("none", "stuck"), "stable"),
    ("oscillator", ("none",), "marginal"),       # eigenvalues on the unit circle
    ("spiral", ("none",), "antistable"),  # anti-stable complex pair
    # the spiral with its stuck actuator and the largest anti-stable plants run in the slow set (the
    # fault-free spiral checks the same anti-stable branch; di1 and stable3 a stuck fault)
    pytest.param("spiral", ("stuck",), "antistable", marks=pytest.mark.slow),
    pytest.param("mixed", ("none",), "antistable", marks=pytest.mark.slow),  # real + complex anti-stable
    pytest.param("many8", ("none", "stuck"), "antistable", marks=pytest.mark.slow),  # eight actuators, d = 2
]


@pytest.mark.parametrize("name, faults, kind", ZOO)
def test_zoo_plant(tmp_path, name, faults, kind):
    """Each row: known status, r_lo > 0 certified, r_lo <= true NCR radius <= r_ncr (anti-stable plants)."""
    path = PLANTS / f"{name}.toml"
    plant = load_plant(path)
    rays = "sphere:3" if name == "mixed" else "sphere:4"
    df = estimate(EstimateConfig(plant=str(path), faults=faults, rays=rays, r_cap=20.0, jobs=1,
                                 out=str(tmp_path / "z.parquet")))
    assert len(df) == len(faults) * 2 * int(rays.split(":")[1])
    for (fault, controller), part in df.groupby(["fault", "controller"]):
        loop = ClosedLoop(plant, fault, controller)
        V = controller_set(loop.ctl)
        for _, row in part.iterrows():
            assert row.status in RAY_STATUSES and row.status != "solver_failed", row.status
            assert row.r_lo > 0
            d = row[[f"d_{i}" for i in range(plant.n)]].to_numpy(float)
            assert loop.run(row.r_lo * d, 6 * loop.max_steps)[0] == CONVERGED  # within the retry budget
            if kind != "antistable":
                assert not np.isfinite(row.r_ncr)  # the NCR is the whole space
                continue
            r_true = n_step_radius(plant.A, plant.Bv, d, V, N=600)  # inner bound, converged to ~1e-7
            assert row.r_lo <= r_true * (1 + 1e-6) <= row.r_ncr * (1 + 2e-6)
            assert row.status == "ok"
            assert row.r_lo >= 0.5 * r_true  # an aggressive MPC gets close to the bound


# spiral through the CLI runs in the slow set: test_zoo_plant[spiral] estimates it, oscillator takes the
# CLI path
@pytest.mark.parametrize("name", [pytest.param("spiral", marks=pytest.mark.slow), "oscillator"])
def test_zoo_plant_through_the_cli(tmp_path, name):
    """``doa estimate --plant FILE`` runs without a traceback on a complex pair and an oscillator."""
    out = tmp_path / f"{name}.parquet"
    # a coarse bracket (tol 0.5: 11 runs per ray instead of 31): the CLI path is what is checked here
    res = CliRunner().invoke(app, ["estimate", "--plant", str(PLANTS / f"{name}.toml"), "--rays", "sphere:2",
                                   "--max-steps", "300", "--tol", "0.5", "--out", str(out), "--quiet",
                                   "--no-figure"])
    assert res.exit_code == 0, res.output
    assert out.is_file()


def test_too_unstable_plant_is_refused_in_one_line(tmp_path):
    """A discrete eigenvalue of 1e3 (once a LinAlgError) is refused naming the prediction gain."""
    src = (PLANTS / "spiral.toml").read_text()
    A = "A = [[1000.0, 0.0], [0.0, 0.5]]"
    bad = tmp_path / "fast.toml"
    bad.write_text("\n".join(A if line.startswith("A = ") else line for line in src.splitlines()))
    res = CliRunner().invoke(app, ["estimate", "--plant", str(bad), "--rays", "sphere:2", "--out",
                                   str(tmp_path / "f.parquet"), "--quiet"])
    assert res.exit_code == 2
    assert "prediction gain" in res.output and "spectral radius of A 1000" in res.output
    assert "Traceback" not in res.output
