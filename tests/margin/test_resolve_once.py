"""A margin job resolves once: the plant loaded once (when the job is read), each estimate validated once,
each (condition, controller) closed loop built once and shared by the estimate and the probes."""

from __future__ import annotations

from collections import Counter

import doa.estimator.worker as worker
import doa.figures.domain as domain
import doa.margin.spec as spec
import doa.plant.model as model
from doa.estimator.config import EstimateConfig
from doa.loop.closedloop import ClosedLoop
from doa.margin.job import run_margins
from doa.margin.spec import parse_margin_job

X0_DEG = [5.0, 5.0, 20.0, 10.0, 5.0]  # the report's Example 1 start (jobs/example1-admire.toml)


def test_a_margin_job_loads_validates_and_builds_each_thing_once(tmp_path, monkeypatch):
    calls: Counter = Counter()
    real_load, real_validate = model.load_plant, EstimateConfig.check
    counted_load = lambda *a, **k: (calls.update(["load"]), real_load(*a, **k))[1]  # noqa: E731
    monkeypatch.setattr(model, "load_plant", counted_load)
    monkeypatch.setattr(spec, "load_plant", counted_load)
    monkeypatch.setattr(EstimateConfig, "check",
                        lambda self: (calls.update(["validate"]), real_validate(self))[1])
    built: Counter = Counter()

    class Counted(ClosedLoop):
        def __init__(self, plant, fault, controller, params=None, *args, **kwargs):
            built[(plant.content_hash, fault, controller)] += 1
            super().__init__(plant, fault, controller, params, *args, **kwargs)

    monkeypatch.setattr(worker, "ClosedLoop", Counted)
    worker._LOOPS.clear()
    table = {"name": "t", "plant": "admire", "x0_deg": X0_DEG, "controllers": ["fca", "standard"], "jobs": 1,
             "out": str(tmp_path / "m.parquet"), "figures": str(tmp_path / "fig"),
             "scan": [{"name": "x0", "scalar": "x0_scale", "tol": 1e-2, "rays": "grid:2", "doa_figures": True,
                       "conditions": [{"fault": "tighter"}]}]}
    job = parse_margin_job(table, tmp_path / "job.toml")
    assert calls["load"] == 1
    monkeypatch.setattr(domain, "plant_for", lambda df, plant=None: plant or 1 / 0)  # figures get the plant
    df = run_margins(job)
    assert calls["load"] == 1  # nothing reloads it: the estimates and the figures receive it
    assert calls["validate"] == 2  # two estimates (along x0, along the grid rays), each validated once
    assert len(built) == 2 and set(built.values()) == {1}, built  # fca and standard under `tighter`
    assert len(df) == 2 + 2 * 2 and set(df[df.direction == "x0"].status) == {"ok"}
    assert (tmp_path / "fig").is_dir() and any((tmp_path / "fig").glob("*.png"))
