"""Issue 23, for people who use the tool every day: the API matches the plant file, results hard to misread,
the shipped jobs run from anywhere, help readable.  Each test failed on the code before and passes now."""

from __future__ import annotations

import os

import numpy as np
import pytest

from doa.core.errors import DoaError, FaultError
from tests.cli_runner import cli_in as _cli


def test_the_package_exports_the_api_of_one_estimate():
    import doa
    from doa.estimator.batch import EstimateConfig, estimate
    from doa.plant.model import Plant, load_plant

    assert (doa.Plant, doa.EstimateConfig, doa.estimate, doa.load_plant) == (Plant, EstimateConfig, estimate,
                                                                             load_plant)
    assert {"Plant", "EstimateConfig", "estimate", "load_plant"} <= set(doa.__all__)


def _ship(**kw):
    from doa import Plant

    A = np.array([[1.0, 0.1], [0.0, 0.9]])
    return Plant.from_state_space(A, np.eye(2), np.eye(2), np.array([[1.0, 1.0, 0.0], [0.0, 1.0, 1.0]]),
                                  -1.0, 1.0, Ts=0.1, name="ship",
                                  actuator_names=["prop_port", "prop_stbd", "bow"], **kw)


def test_units_from_python_are_the_plant_files_keys():
    p = _ship(output_units=["m", "rad"], actuator_units=["N", "N", "N"], virtual_units=["N", "N m"],
              state_units=["m", "rad"])
    assert p.output_units == ("m", "rad") and p.actuator_units == ("N",) * 3
    assert p.virtual_units == ("N", "N m") and p.state_units == ("m", "rad")
    with pytest.raises(DoaError, match="state_units"):
        _ship(state_units=["m"])


def test_a_plant_file_takes_state_units(tmp_path):
    from pathlib import Path

    from doa.plant.model import load_plant

    text = (Path(__file__).parents[1] / "plants" / "di1.toml").read_text()
    (tmp_path / "u.toml").write_text('state_units = ["m", "m/s"]\n' + text)
    assert load_plant(str(tmp_path / "u.toml")).state_units == ("m", "m/s")


def test_errors_name_actuators_by_their_names():
    from doa.controllers.allocation import build_allocator

    p = _ship(faults={"stuck": {"stuck": [{"actuator": 2, "position": 0.9}]}})
    with pytest.raises(FaultError, match=r"actuator \d \((prop_port|prop_stbd|bow)\)"):
        build_allocator(p.B, p.fault("stuck"), names=p.actuator_names, lo=np.array([-1.0, -1.0, -0.01]),
                        hi=np.array([1.0, 1.0, 0.01]))


def test_the_api_validates_its_options_like_the_command_line():
    from doa import EstimateConfig
    from doa.core.errors import JobError

    with pytest.raises(JobError, match="out: got 5"):
        EstimateConfig(plant="mimo2x5", out=5).validate()
    with pytest.raises(JobError, match="jobs: got 2.5"):
        EstimateConfig(plant="mimo2x5", jobs=2.5).validate()
    cfg = EstimateConfig(plant="mimo2x5", tol=np.float32(0.01))
    cfg.validate()
    assert type(cfg.tol) is float


def test_other_outputs_get_another_default_file_name():
    from doa import EstimateConfig

    a = EstimateConfig(plant="mimo2x5", faults=("stuck",)).default_out()
    b = EstimateConfig(plant="mimo2x5", faults=("stuck",), outputs=(1, 0)).default_out()
    assert a.name == "mimo2x5-stuck-grid32.parquet" and b.name == "mimo2x5-stuck-grid32-y10.parquet"


def test_controller_all_skips_a_refused_controller_with_a_note(monkeypatch):
    from doa import EstimateConfig
    from doa.estimator import worker
    from doa.estimator.config import without_refused

    real = worker.closed_loop

    def refusing(plant, fault, controller, *a, **k):
        if controller == "unconstrained":
            raise FaultError(f"controller 'unconstrained' under fault {fault!r} does not have the origin as "
                             "an equilibrium (offset of 1.16e-06)")
        return real(plant, fault, controller, *a, **k)

    monkeypatch.setattr(worker, "closed_loop", refusing)
    cfg, notes = without_refused(EstimateConfig(plant="mimo2x5", faults=("stuck",),
                                                controllers=("fca", "standard", "unconstrained")))
    assert cfg.controllers == ("fca", "standard")
    assert len(notes) == 1 and "'unconstrained' skipped" in notes[0] and "1.16e-06" in notes[0]
    with pytest.raises(FaultError):
        without_refused(EstimateConfig(plant="mimo2x5", faults=("stuck",), controllers=("unconstrained",)))


def test_help_shows_readable_metavars(tmp_path):
    res = _cli(["estimate", "--help"], tmp_path)
    assert res.exit_code == 0
    assert "<bool>" not in res.output and "<list[" not in res.output and "<str>" not in res.output
    assert "TEXT" in res.output and "INTEGER" in res.output


def test_doa_jobs_lists_the_shipped_jobs_and_run_takes_a_name(tmp_path):
    from doa.core.jobfiles import find_job, jobs_folder

    res = _cli(["jobs"], tmp_path)
    assert res.exit_code == 0, res.output
    assert any(line.split()[:2] == ["figs10-12", "estimate"] for line in res.output.splitlines())
    old = os.getcwd()
    os.chdir(tmp_path)
    try:
        assert find_job("smoke") == jobs_folder() / "smoke.toml"
        assert find_job("jobs/smoke.toml") == jobs_folder() / "smoke.toml"  # none here: the shipped one
    finally:
        os.chdir(old)


def test_a_shipped_job_writes_under_the_working_folder(tmp_path):
    from doa.core.jobfiles import read_job
    from doa.estimator.jobs import estimate_config
    from doa.margin.spec import parse_margin_job

    old = os.getcwd()
    os.chdir(tmp_path)
    try:
        cfg, figures = estimate_config(*read_job("figs10-12")[1:])
        margin = parse_margin_job(*read_job("margin-example2")[1:])
    finally:
        os.chdir(old)
    assert cfg.out == "results/figs10-12.parquet" and figures == "results/figs10-12"
    assert margin.out == "results/margin-example2.parquet"
    assert margin.scans[0].scenario.out == "results/example2-robot.parquet"


def test_run_of_an_estimate_job_writes_figures_like_estimate(tmp_path):
    (tmp_path / "j.toml").write_text('[estimate]\nplant = "mimo2x5"\nfaults = ["stuck"]\n'
                                     'controllers = ["fca"]\nrays = "grid:4"\njobs = 1\n'
                                     'out = "r/e.parquet"\n')
    res = _cli(["run", "j.toml", "--quiet"], tmp_path)
    assert res.exit_code == 0, res.output
    assert (tmp_path / "r" / "doa-e-stuck.png").is_file(), sorted(p.name for p in (tmp_path / "r").iterdir())


def test_capped_rays_flag_the_domain_size_as_a_lower_bound():
    import pandas as pd

    from doa.cli.plot import lower_bound_notes

    df = pd.DataFrame({"fault": ["stuck"] * 4, "controller": ["fca", "fca", "standard", "standard"],
                       "status": ["ok", "ok", "capped", "ok"]})
    df.attrs["config"] = {"r_cap": 1e6}
    notes = lower_bound_notes(df)
    assert notes == ["standard under stuck: 1 of 2 rays capped at r_cap = 1e+06 (no boundary found): its "
                     "area or volume is a lower bound"]


def test_ratio_columns_are_labelled_when_beliefs_are_mixed():
    import pandas as pd

    from doa.cli.plot import BELIEF_NOTE, belief_notes

    df = pd.DataFrame({"fault": ["none", "none"], "believed": ["none", "stbd_weak"],
                       "detection_delay": [0, 0]})
    assert belief_notes(df) == [BELIEF_NOTE]
    assert belief_notes(df.iloc[:1]) == []
