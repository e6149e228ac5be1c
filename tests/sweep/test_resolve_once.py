"""A sweep resolves once and passes the result on: counted, as the estimator's loop builds are counted.

For a ``[sweep]`` job run with ``doa run`` (:func:`doa.sweep.sweeps.sweep_job`): the plant is loaded once,
the base configuration validated once, each point's fault parameters checked once, each (point, controller,
fault) closed loop built once (in this process, ``jobs = 1``), and the rows are those of plain estimates.
"""

from __future__ import annotations

from collections import Counter

import numpy as np

import doa.estimator.worker as worker
import doa.plant.faultparams as faultparams
import doa.plant.model as model
import doa.sweep.points as points
from doa.estimator.config import EstimateConfig
from doa.loop.closedloop import ClosedLoop


def _count(monkeypatch, module, name, counter, key=None):
    real = getattr(module, name)

    def counted(*args, **kwargs):
        counter[key or name] += 1
        return real(*args, **kwargs)

    monkeypatch.setattr(module, name, counted)


def test_a_sweep_loads_checks_and_builds_each_thing_once(tmp_path, scalar_plant_file, monkeypatch):
    from doa.sweep.sweeps import sweep_job

    calls: Counter = Counter()
    _count(monkeypatch, model, "load_plant", calls)
    _count(monkeypatch, points, "check_fault_params", calls)
    _count(monkeypatch, faultparams, "check_fault_params", calls)
    real_validate = EstimateConfig.check
    monkeypatch.setattr(EstimateConfig, "check",
                        lambda self: (calls.update(["validate"]), real_validate(self))[1])
    built: Counter = Counter()

    class Counted(ClosedLoop):
        def __init__(self, plant, fault, controller, params=None, *args, **kwargs):
            built[(plant.content_hash, fault, controller)] += 1
            super().__init__(plant, fault, controller, params, *args, **kwargs)

    monkeypatch.setattr(worker, "ClosedLoop", Counted)
    worker._LOOPS.clear()
    plant = scalar_plant_file(lam=1.5, N=5, Q=10.0)
    dirs = tmp_path / "dirs.csv"
    dirs.write_text("1\n-1\n")
    table = {"plant": str(plant), "faults": ["none", "stuck"], "directions": str(dirs), "tol": 1e-2,
             "jobs": 1,
             "out": str(tmp_path / "out" / "lim.parquet"), "grid": {"limit_scale": [1.0, 0.2]}}
    res = sweep_job(table, tmp_path / "job.toml")
    assert calls["load_plant"] == 1  # sweep_from_table's load serves the plan, the runs and the metadata
    assert calls["validate"] == 1
    assert calls["check_fault_params"] == 2  # once per point
    # 2 points x 2 controllers x 2 faults; the 2 stuck loops at limit_scale 0.2 are infeasible (FaultError)
    assert len(built) == 8 and set(built.values()) == {1}, built
    assert len(res.rows) == 2 * 2 * 2 + 2 * 2  # every feasible (point, controller, fault) on 2 rays

    # the rows are those of plain estimates of the same points (resolved the ordinary way)
    from doa.estimator.batch import estimate

    ref = estimate(EstimateConfig(plant=str(plant), faults=("none", "stuck"), directions=str(dirs),
                                  rays="file",
                                  tol=1e-2, jobs=1, out=str(tmp_path / "ref.parquet")))
    mine = res.rows[res.rows.limit_scale == 1.0].sort_values(["fault", "controller", "ray"])
    ref = ref.sort_values(["fault", "controller", "ray"])
    assert np.array_equal(mine.r_lo.to_numpy(), ref.r_lo.to_numpy())
    assert np.array_equal(mine.r_hi.to_numpy(), ref.r_hi.to_numpy())


def test_resolve_keeps_one_worker_count(tmp_path, scalar_plant_file):
    """``jobs`` travels as one value: the resolved estimate's configuration holds the clamped count."""
    from doa.estimator.config import resolve
    from doa.estimator.pool import cpu_count

    dirs = tmp_path / "dirs.csv"
    dirs.write_text("1\n-1\n")
    est = resolve(EstimateConfig(plant=str(scalar_plant_file()), faults=("none",), directions=str(dirs),
                                 rays="file", jobs=cpu_count() + 3, out=str(tmp_path / "o.parquet")))
    assert est.jobs == est.config.jobs == cpu_count()
    assert est.notes == (f"--jobs {cpu_count() + 3} is above the {cpu_count()} CPUs available: using "
                         f"{cpu_count()} workers",)
