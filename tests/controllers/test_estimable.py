"""Controllers declare what the estimator needs (the Estimable protocol), found by the public registry.

``doa estimate --controller`` and job files take any estimable name, ``all`` or ``both``.
"""

from __future__ import annotations

import pandas as pd
import pytest
from typer.testing import CliRunner

from doa.cli.app import app
from doa.controllers import (
    Estimable,
    controller_class,
    controller_names,
    controller_params,
    estimable_controllers,
    is_estimable,
    make_controller,
    resolve_controllers,
)
from doa.core.errors import ControllerError, DoaError
from doa.estimator.jobs import estimate_config
from doa.loop.closedloop import ClosedLoop

from ..conftest import REPO

runner = CliRunner()
ALL = ("fca", "fca-terminal", "standard", "standard-terminal", "unconstrained")  # `all`


def test_estimable_controllers_are_declared(mimo):
    """Estimability is a declared flag, per class and (when parameters take it away) per instance."""
    assert estimable_controllers() == ["fca", "fca-terminal", "standard", "standard-terminal",
                                       "unconstrained"]
    assert set(controller_names()) == {"fca", "standard", "unconstrained", "dynamic-fca", "fca-terminal",
                                       "standard-terminal"}
    for name in controller_names():
        ctl = make_controller(name, mimo, mimo.fault("stuck")) if name != "dynamic-fca" else None
        if ctl is not None:
            assert isinstance(ctl, Estimable) and is_estimable(ctl)
    assert getattr(controller_class("dynamic-fca"), "estimable", False) is False
    # the qp allocator's static law is estimable; a rate-dependent allocator is not (declared per instance)
    dyn = make_controller("unconstrained", mimo, mimo.fault("none"), allocator="dynamic-qp")
    assert not is_estimable(dyn) and "depends on u(t-1)" in dyn.not_estimable_reason


def test_controller_params_are_the_constructor_arguments():
    """The public parameter lookup reads the constructor signature."""
    assert controller_params("fca") == ["N", "Q_scale", "R_scale", "W_p", "Q", "R", "max_iter"]
    assert controller_params("standard") == ["N", "Q_scale", "R_scale", "target", "Q", "R", "max_iter"]
    assert {"allocator", "N", "Q_scale", "allocator_params"} <= set(controller_params("unconstrained"))
    with pytest.raises(DoaError,
                       match="unknown controller 'pid'; valid: dynamic-fca, fca, fca-terminal, standard"):
        controller_params("pid")


def test_no_module_reads_the_private_registry():
    """Only the registry module itself touches ``_REGISTRY``."""
    for path in (REPO / "doa").rglob("*.py"):
        if path.name != "protocols.py":
            assert "_REGISTRY" not in path.read_text(), path


def test_resolve_controllers_expands_aliases_in_order_without_duplicates():
    """``all`` and ``both`` expand; unknown and non-estimable names list the valid ones."""
    assert resolve_controllers(["all"]) == ALL
    assert resolve_controllers(["both"]) == ("fca", "standard")
    assert resolve_controllers(["unconstrained", "both", "fca"]) == ("unconstrained", "fca", "standard")
    with pytest.raises(ControllerError, match=r"^--controller: got 'pid', expected one of fca, fca-terminal, "
                                              r"standard, standard-terminal, unconstrained, all, both$"):
        resolve_controllers(["fca", "pid"])
    assert resolve_controllers(["dynamic-fca"]) == ("dynamic-fca",)  # estimated by simulation only
    with pytest.raises(ControllerError, match="got no controller"):
        resolve_controllers([])


def test_job_controllers_accept_all(tmp_path):
    """A job file's ``controllers = ["all"]`` is every estimable controller."""
    table = {"plant": "mimo2x5", "controllers": ["all"]}
    cfg, _ = estimate_config(table, tmp_path / "job.toml")
    assert cfg.controllers == ALL
    cfg, _ = estimate_config({"plant": "mimo2x5"}, tmp_path / "job.toml")
    assert cfg.controllers == ("fca", "standard")  # the default, unchanged
    cfg, _ = estimate_config({"plant": "mimo2x5", "controllers": ["dynamic-fca"]}, tmp_path / "job.toml")
    # a dynamic scheme: by simulation only (tests/estimator/test_dynamic_estimate.py)
    assert cfg.controllers == ("dynamic-fca",)


EST = ["estimate", "--plant", "mimo2x5", "--fault", "stuck", "--rays", "grid:2", "--tol", "0.05",
       "--jobs", "1", "--no-figure", "--quiet"]


def test_cli_controller_is_repeatable_and_takes_all(tmp_path):
    """``--controller`` repeats, and takes ``all`` and ``both``."""
    out = tmp_path / "two.parquet"
    res = runner.invoke(app, [*EST, "--controller", "fca", "--controller", "unconstrained",
                              "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert list(pd.read_parquet(out).controller.unique()) == ["fca", "unconstrained"]
    out = tmp_path / "all.parquet"
    res = runner.invoke(app, [*EST, "--controller", "all", "--out", str(out)])
    assert res.exit_code == 0, res.output
    df = pd.read_parquet(out)
    assert list(df.controller.unique()) == list(ALL)
    # standard MPC and unconstrained MPC + qp share the admissible set (the attainable set): same NCR bound
    ncr = df.pivot(index="ray", columns="controller", values="r_ncr")
    pd.testing.assert_series_equal(ncr.standard, ncr.unconstrained, check_names=False, rtol=1e-12)
    out = tmp_path / "both.parquet"
    res = runner.invoke(app, [*EST, "--controller", "both", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert list(pd.read_parquet(out).controller.unique()) == ["fca", "standard"]


def test_job_file_with_all_runs(tmp_path):
    """A job with ``controllers = ["all"]`` runs every estimable controller."""
    job = tmp_path / "job.toml"
    out = tmp_path / "job.parquet"
    job.write_text(f'[estimate]\nplant = "mimo2x5"\nfaults = ["stuck"]\ncontrollers = ["all"]\n'
                   f'rays = "grid:2"\ntol = 0.05\njobs = 1\nout = "{out.as_posix()}"\n')
    res = runner.invoke(app, ["run", str(job), "--quiet", "--no-figure"])
    assert res.exit_code == 0, res.output
    assert list(pd.read_parquet(out).controller.unique()) == list(ALL)


@pytest.mark.parametrize("argv, fragment", [
    (["--controller", "dynamic-fca"],
     "dynamic-fca needs rate limits: fault 'stuck' of plant 'mimo2x5' has none"),
    (["--controller", "fca", "--controller", "lqr"],
     "--controller: got 'lqr', expected one of fca, fca-terminal, standard, standard-terminal, "
     "unconstrained, all, both"),
])
def test_cli_bad_controller_is_one_line(argv, fragment):
    """A bad ``--controller`` is one line listing the valid names, exit code 2."""
    res = runner.invoke(app, [*EST, *argv])
    assert res.exit_code == 2
    assert fragment in res.output and len(res.output.strip().splitlines()) == 1


def test_closed_loop_refuses_an_instance_that_is_not_estimable(mimo):
    """Parameters that take certified estimability away are refused with the reason, or (a dynamic allocator)
    estimated by simulation only."""
    loop = ClosedLoop(mimo, "none", "unconstrained", {"allocator": "dynamic-qp"})
    assert loop.simulated and not loop.certified and loop.cert is None
    with pytest.raises(ControllerError, match="gamma = inf"):
        ClosedLoop(mimo, "none", "unconstrained", {"allocator_params": {"gamma": float("inf")}})
