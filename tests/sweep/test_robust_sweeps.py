"""The robust sweep knobs against the decoupled scalar-modes plant, whose domains are known in closed form.

``tests/plants/decoupled.toml``: ``x_i+ = a_i x_i + v_i + w_i``, ``a = (1.05, 1.1)``.  With the true plant's
``A`` scaled by ``s_A`` and ``B`` by ``s_B`` and the disturbance box scaled by ``s_w``, the robust domain per
axis side is ``(s_B g - s_w w) / (s_A a - 1)`` (``g`` the model's attainable bound of ``v_i`` on that side):
``v_max / (a_true - 1)`` undisturbed.  A stuck-position estimate off by ``e != 0`` leaves the origin no fixed
point of the true loop (the controller's offset is ``-e`` on ``v_1``): the domain of the origin is empty.
"""

from __future__ import annotations

import numpy as np
import pytest

from doa import EstimateConfig, estimate
from doa.core.errors import DoaError, JobError
from doa.loop.closedloop import ClosedLoop
from doa.plant.mismatch import believed_stuck
from doa.plant.model import load_plant
from doa.sweep.sweeps import expand, run_sweep, sweep_from_table

from ..conftest import REPO
from ..loop.test_robust import RANGES, check_rows

PLANT = str(REPO / "tests" / "plants" / "decoupled.toml")
A = np.array([1.05, 1.1])
GUST = np.array([0.2, 0.1])


def scaled_ranges(s_B):
    return {f: [(s_B * lo, s_B * hi) for lo, hi in r] for f, r in RANGES.items()}


def check(df, s_A=1.0, s_B=1.0, s_w=0.0):
    """The rows against ``(s_B g - s_w w) / (s_A a - 1)`` per axis side (as in tests/loop/test_robust.py)."""
    ranges = scaled_ranges(s_B)
    check_rows(df, tuple(s_A * A), tuple(s_w * GUST), ranges, ranges)


def est(tmp_path, name, **kw):
    cfg = EstimateConfig(plant=PLANT, faults=kw.pop("faults", ("none", "stuck")),
                         rays=kw.pop("rays", "grid:8"), jobs=1, out=str(tmp_path / f"{name}.parquet"), **kw)
    return estimate(cfg)


@pytest.mark.parametrize("s_A, s_B", [(1.03, 1.0), (1.0, 0.9), (0.98, 1.1)])
def test_mismatch_knobs_give_the_true_plants_domain(tmp_path, s_A, s_B):
    """Both controllers, no fault and stuck: ``v_max / (a_true - 1)`` with the true B's bounds, certified."""
    df = est(tmp_path, "m", mismatch_A=s_A, mismatch_B=s_B)
    assert set(df.status) == {"ok"} and set(df.decided_by) == {"terminal_set/ncr_bound"}
    assert set(df.controller) == {"fca", "standard"}
    check(df, s_A, s_B)


def test_mismatch_and_disturbance_together(tmp_path):
    """A faster true plant under half the gust: ``(g - w/2) / (1.03 a - 1)``, simulated convergence."""
    df = est(tmp_path, "mw", mismatch_A=1.03, disturbances=("gust",), disturbance_scale=0.5,
             controllers=("fca",))
    assert set(df.status) == {"ok_simulated"}
    check(df, 1.03, 1.0, 0.5)


def test_stuck_error_leaves_the_origin_no_fixed_point(tmp_path):
    """Believed 0.25, true 0.3: the true loop settles off the origin (no_equilibrium, an empty domain)."""
    df = est(tmp_path, "e", faults=("stuck",), stuck_error=-0.05, rays="grid:4")
    assert set(df.status) == {"no_equilibrium"} and (df.r_hi == 0).all() and (df.r_lo == 0).all()
    # independently: the controller designed for 0.25 acting on the plant at 0.3 settles at x1 != 0
    plant = load_plant(PLANT)
    design = believed_stuck(plant, -0.05, ("stuck",))
    assert design.fault("stuck").stuck == ((2, 0.25),) and plant.fault("stuck").stuck == ((2, 0.3),)
    loop = ClosedLoop(plant, "stuck", "fca", model=design)
    x = np.array([0.5, 0.5])
    for _ in range(3000):
        x = loop.plant_step.next(x, loop.plant_step.clip(loop.ctl.step(x).u))
    assert abs(x[1]) < 1e-9 and abs(x[0]) > 1e-3  # the mode of v1 = u1 + u3 holds an offset


@pytest.mark.parametrize("kw, fragment", [
    ({"stuck_error": 0.1, "faults": ("none",)}, "stuck_error: got 0.1, but fault 'none' of plant 'decoupled' "
                                                "has no stuck actuator"),
    ({"stuck_error": 0.8, "faults": ("stuck",)}, "stuck_error: got 0.8, which puts the believed position of "
                                                 "actuator 3 at 1.1, outside its limits [-1, 1]"),
    ({"mismatch_A": 0.0}, "mismatch_A: got 0.0, expected a positive scale up to 10"),
    ({"mismatch_B": float("nan")}, "mismatch_B: got nan, expected a finite number"),
    ({"disturbance_scale": -1.0, "disturbances": ("gust",)}, "disturbance_scale: got -1.0, expected a finite "
                                                              "number >= 0"),
])
def test_bad_knobs_are_one_line(tmp_path, kw, fragment):
    with pytest.raises(DoaError) as exc:
        est(tmp_path, "bad", **kw)
    assert fragment in str(exc.value) and "\n" not in str(exc.value)


def _sweep(tmp_path, points, **kw):
    table = {"plant": PLANT, "faults": ["none", "stuck"], "controllers": ["fca"], "rays": "grid:8", "jobs": 1,
             "out": str(tmp_path / "sweep.parquet"), **kw, "points": points}
    return run_sweep(sweep_from_table(table, tmp_path / "job.toml")[0])


def test_sweep_of_the_robust_knobs(tmp_path):
    """Each point of a [sweep] over the knobs is its closed form; the knobs are columns of the rows."""
    points = [{"mismatch_A": 1.0}, {"mismatch_A": 1.03}, {"mismatch_B": 0.9}, {"disturbance_scale": 0.5},
              {"mismatch_A": 1.03, "disturbance_scale": 0.5}]
    df = _sweep(tmp_path, points, disturbances=["gust"], disturbance_scale=0.0)
    assert {"mismatch_A", "mismatch_B", "disturbance_scale"} <= set(df.columns)
    assert df.mismatch_A.dtype == np.float64
    seen = 0
    for p in points:
        sel = np.ones(len(df), dtype=bool)
        for name in ("mismatch_A", "mismatch_B", "disturbance_scale"):
            col = df[name]
            sel &= (col == p[name]).to_numpy() if name in p else col.isna().to_numpy()
        g = df[sel]
        assert len(g) == 16, p
        seen += len(g)
        check(g, p.get("mismatch_A", 1.0), p.get("mismatch_B", 1.0), p.get("disturbance_scale", 0.0))
        assert set(g.status) == ({"ok_simulated"} if p.get("disturbance_scale") else {"ok"})
    assert seen == len(df)
    again = _sweep(tmp_path, points, disturbances=["gust"], disturbance_scale=0.0)
    assert again.attrs["computed"] == 0  # every point has its own run file: a rerun computes nothing


def test_sweep_of_the_stuck_error(tmp_path):
    """``stuck_error = 0`` is the plant file's loop (its closed form); ``-0.05`` an empty domain."""
    df = _sweep(tmp_path, [{"stuck_error": 0.0}, {"stuck_error": -0.05}], faults=["stuck"])
    zero, off = df[df.stuck_error == 0.0], df[df.stuck_error == -0.05]
    assert len(zero) == 8 and len(off) == 8
    check(zero)
    assert set(off.status) == {"no_equilibrium"} and (off.r_lo == 0).all()


@pytest.mark.parametrize("grid, match", [
    ({"mismatch_A": [-1.0]}, "sweep parameter mismatch_A: got -1.0, expected a positive scale"),
    ({"stuck_error": ["big"]}, "sweep parameter stuck_error: got 'big', expected a finite number"),
    ({"disturbance_scale": [-0.5]},
     "sweep parameter disturbance_scale: got -0.5, expected a finite number >= 0"),
])
def test_bad_robust_sweep_values(grid, match):
    with pytest.raises(JobError, match=match) as exc:
        expand(grid, None, m=3, fault_names=("none", "stuck"))
    assert "\n" not in str(exc.value)


def test_knobs_at_their_defaults_enter_neither_the_hash_nor_the_loop():
    """robust_setup: defaults give the plant itself, no loop keyword, no record; a knob set: all three."""
    from doa.estimator.robust import robust_setup

    plant = load_plant(PLANT)
    design, kw, rec = robust_setup(EstimateConfig(plant=PLANT, mismatch_A=1.0, stuck_error=0.0), plant)
    assert design is plant and kw == {} and rec == {}
    design, kw, rec = robust_setup(EstimateConfig(plant=PLANT, mismatch_A=1.03), plant)
    assert design is plant and rec["mismatch"] == {"mismatch_A": 1.03}
    np.testing.assert_array_equal(kw["true_plant"].A, 1.03 * plant.A)
    assert kw["true_plant"].content_hash not in (plant.content_hash, "")
    design, kw, rec = robust_setup(EstimateConfig(plant=PLANT, faults=("stuck",), stuck_error=-0.05), plant)
    assert design.fault("stuck").stuck == ((2, 0.25),) and kw["true_plant"] is plant
