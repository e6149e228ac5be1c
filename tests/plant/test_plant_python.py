"""Plants from Python: matrices, python-control and scipy.signal systems, validated like plant files."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.linalg import expm

from doa.core.errors import PlantError
from doa.estimator.batch import EstimateConfig, prepare
from doa.plant.model import Plant, load_plant, plant_label, resolve_plant

from ..conftest import REPO

MIMO = load_plant("mimo2x5")
THR = load_plant("thrusters3")


def mimo_from_python(**kw) -> Plant:
    d = MIMO.defaults
    faults = {"none": {}, "stuck": {"stuck": [{"actuator": 2, "position": 0.5}]}}
    args = dict(Ts=1.0, name="mimo_py", faults=faults,
                controller={"N": d.N, "Q": d.Q, "R_v": d.R_v, "R_u": d.R_u, "W_p": d.W_p},
                state_names=MIMO.state_names)
    args.update(kw)
    return Plant.from_state_space(MIMO.A, MIMO.Bv, MIMO.C, MIMO.B, MIMO.limits.lo, MIMO.limits.hi, **args)


def test_from_state_space_equals_the_plant_file():
    p = mimo_from_python()
    for attr in ("A", "Bv", "C", "B"):
        np.testing.assert_array_equal(getattr(p, attr), getattr(MIMO, attr))
    assert p.state_names == MIMO.state_names and p.n == 14 and p.m == 5 and p.path == ""
    assert p.fault("stuck").stuck == MIMO.fault("stuck").stuck
    np.testing.assert_array_equal(p.defaults.Q, MIMO.defaults.Q)


def test_content_hash_follows_the_matrices():
    a, b = mimo_from_python(), mimo_from_python()
    assert a.content_hash == b.content_hash and len(a.content_hash) == 64
    A2 = MIMO.A.copy()
    A2[0, 0] += 1e-15 * max(1.0, abs(A2[0, 0]))  # one ulp-scale change is another plant
    c = Plant.from_state_space(A2, MIMO.Bv, MIMO.C, MIMO.B, -1.0, 1.0, Ts=1.0, name="mimo_py")
    d = Plant.from_state_space(MIMO.A, MIMO.Bv, MIMO.C, MIMO.B, -1.0, 1.0, Ts=1.0, name="mimo_py")
    assert c.content_hash != d.content_hash != a.content_hash


def test_python_plant_estimate_reuses_rows_and_records_name_and_hash(tmp_path):
    """A Plant in EstimateConfig: rows as for the plant file; a second run computes nothing (same hash)."""
    from doa.estimator.batch import estimate

    p = mimo_from_python()
    out = tmp_path / "py.parquet"
    cfg = EstimateConfig(plant=p, faults=("stuck",), controllers=("fca",), rays="grid:2", tol=1e-2, jobs=1,
                         out=str(out))
    df = estimate(cfg)
    ref = estimate(EstimateConfig(plant="mimo2x5", faults=("stuck",), controllers=("fca",), rays="grid:2",
                                  tol=1e-2, jobs=1, out=str(tmp_path / "file.parquet")))
    np.testing.assert_array_equal(df.r_lo.to_numpy(), ref.r_lo.to_numpy())
    record = json.loads(df.attrs["config"]) if isinstance(df.attrs.get("config"), str) else df.attrs["config"]
    assert record["plant"] == "mimo_py" and record["plant_hash"] == p.content_hash
    again = estimate(cfg)
    assert again.attrs["computed"] == 0
    assert cfg.default_out().name == "mimo_py-stuck-grid2.parquet"


def test_plant_by_path_is_named_by_its_name_field(tmp_path):
    f = tmp_path / "some-file.toml"
    text = (REPO / "plants" / "mimo2x5.toml").read_text()
    f.write_text(text.replace('name = "mimo2x5"', 'name = "renamed"'))
    cfg = EstimateConfig(plant=str(f), faults=("stuck",))
    assert cfg.default_out().as_posix() == "results/renamed-stuck-grid32.parquet"
    assert plant_label("mimo2x5") == "mimo2x5" and plant_label(MIMO) == "mimo2x5"
    assert prepare(EstimateConfig(plant=str(f), faults=("stuck",), rays="grid:2")).plant.name == "renamed"


def test_resolve_plant_accepts_plant_name_path_and_refuses_others():
    assert resolve_plant(MIMO) is MIMO
    assert resolve_plant("mimo2x5").content_hash == MIMO.content_hash
    assert resolve_plant(REPO / "plants" / "mimo2x5.toml").content_hash == MIMO.content_hash
    with pytest.raises(PlantError, match="^plant: got a dict, expected a Plant, a plant name or a path"):
        resolve_plant({"A": 1})
    with pytest.raises(PlantError, match="got a dict"):
        prepare(EstimateConfig(plant={"A": 1}))


@pytest.mark.parametrize("kwargs, fragment", [
    (dict(faults="stuck"), "field 'faults': got 'stuck', expected a table"),
    (dict(faults={"stuck": {"stuk": [{"actuator": 2, "position": 0.5}]}}),
     "unknown key 'faults.stuck.stuk' (did you mean 'stuck'?)"),
    (dict(faults={"weak": {"effectiveness": [0.5] * 4}}),
     "field 'faults.weak.effectiveness': got 'shape (4,)'"),
    (dict(controller={"N": 100000}), "field 'controller.N': got 100000, expected a horizon of at most 1000"),
    (dict(controller={"horizon": 5}), "unknown key 'controller.horizon'"),
    (dict(state_names=5), "field 'model.state_names': got 5, expected a list of 14 names"),
    (dict(state_names=["a"] * 14), "expected distinct names"),
    (dict(Ts=0.0), "field 'sampling_time': got 0.0, expected a positive number of seconds"),
    (dict(name="a b"), "field 'name': got 'a b', expected a name"),
])
def test_python_plants_fail_like_plant_files(kwargs, fragment):
    with pytest.raises(PlantError) as exc:
        mimo_from_python(**kwargs)
    msg = str(exc.value)
    assert "\n" not in msg and fragment in msg, msg


def test_bad_matrices_are_one_line_errors():
    with pytest.raises(PlantError, match="field 'model.Bv': got 'shape \\(3, 2\\)', expected 14 rows"):
        Plant.from_state_space(MIMO.A, np.ones((3, 2)), MIMO.C, MIMO.B, -1, 1, Ts=1.0)
    with pytest.raises(PlantError, match="field 'model.A'.*finite numbers"):
        Plant.from_state_space(np.full((14, 14), np.nan), MIMO.Bv, MIMO.C, MIMO.B, -1, 1, Ts=1.0)
    with pytest.raises(PlantError, match="field 'model.A'.*expected a numeric matrix"):
        Plant.from_state_space(MIMO.A * 1j, MIMO.Bv, MIMO.C, MIMO.B, -1, 1, Ts=1.0)


def test_continuous_matrices_are_discretised_with_a_zero_order_hold():
    Ac = np.array([[0.0, 1.0], [2.0, -0.5]])  # one anti-stable real mode
    Bc = np.array([[0.0], [1.0]])
    p = Plant.from_state_space(Ac, Bc, [[1.0, 0.0]], [[1.0, 0.5, -0.5]], -1.0, 1.0, Ts=0.1, continuous=True,
                               name="cont")
    M = expm(np.block([[Ac, Bc], [np.zeros((1, 3))]]) * 0.1)  # Van Loan: [[Ad, Bd], [0, I]]
    np.testing.assert_allclose(p.A, M[:2, :2], atol=1e-13)
    np.testing.assert_allclose(p.Bv, M[:2, 2:], atol=1e-13)
    np.testing.assert_array_equal(p.limits.lo, [-1.0] * 3)


def test_from_control_discrete_continuous_and_labels():
    control = pytest.importorskip("control")
    Ac = np.block([[np.zeros((2, 2)), np.eye(2)], [np.zeros((2, 4))]])
    Bc = np.vstack([np.zeros((2, 2)), np.eye(2) / 2.0])
    C = np.hstack([np.eye(2), np.zeros((2, 2))])
    sysc = control.ss(Ac, Bc, C, 0, states=["x", "y", "xdot", "ydot"], outputs=["x", "y"])
    kw = dict(faults={"none": {}, "stuck": {"stuck": [{"actuator": 3, "position": 0.3}]},
                      "weak": {"effectiveness": [0.5, 1.0, 1.0]}},
              controller={"N": 20, "Q": [10.0, 10.0]}, actuator_names=list(THR.actuator_names),
              description=THR.description)
    p = Plant.from_control(sysc, THR.B, THR.limits.lo, THR.limits.hi, Ts=0.1, name="thrusters3", **kw)
    np.testing.assert_allclose(p.A, THR.A, atol=1e-14)
    np.testing.assert_allclose(p.Bv, THR.Bv, atol=1e-14)
    assert p.state_names == THR.state_names and p.output_names == THR.output_names
    sysd = control.c2d(sysc, 0.1)  # discrete: keeps its own sampling time
    q = Plant.from_control(sysd, THR.B, -1.0, 1.0, name="thr_d")
    assert q.Ts == 0.1
    np.testing.assert_allclose(q.A, THR.A, atol=1e-14)
    with pytest.raises(PlantError, match="^Ts: got 0.2 for a discrete system with sampling time 0.1"):
        Plant.from_control(sysd, THR.B, -1.0, 1.0, Ts=0.2)
    with pytest.raises(PlantError, match="^Ts: got none for a continuous-time system"):
        Plant.from_control(sysc, THR.B, -1.0, 1.0)
    with pytest.raises(PlantError, match="^system: got a feedthrough D"):
        Plant.from_control(control.ss(Ac, Bc, C, np.ones((2, 2))), THR.B, -1.0, 1.0, Ts=0.1)


def test_from_control_scipy_systems():
    import scipy.signal as sig

    lti = sig.StateSpace(np.array([[1.1]]), np.array([[1.0]]), np.array([[1.0]]), np.array([[0.0]]))
    p = Plant.from_control(lti, [[1.0, 1.0, 1.0]], -1.0, 1.0, Ts=0.5, name="scalar_c")
    np.testing.assert_allclose(p.A, [[np.exp(1.1 * 0.5)]], rtol=1e-13)
    np.testing.assert_allclose(p.Bv, [[(np.exp(1.1 * 0.5) - 1) / 1.1]], rtol=1e-13)
    dlti = sig.dlti([1.0], [1.0, -1.5], dt=1.0)  # transfer function 1 / (z - 1.5), converted by to_ss()
    q = Plant.from_control(dlti, [[1.0, 1.0, 1.0]], -1.0, 1.0, name="scalar_d")
    assert q.Ts == 1.0
    np.testing.assert_allclose(np.linalg.eigvals(q.A), [1.5])
    np.testing.assert_allclose(q.C @ q.Bv, [[1.0]])  # first Markov parameter of 1/(z - 1.5)
    with pytest.raises(PlantError, match="^system: got a list, expected a python-control or scipy.signal"):
        Plant.from_control([[1.0]], [[1.0]], -1.0, 1.0, Ts=1.0)
