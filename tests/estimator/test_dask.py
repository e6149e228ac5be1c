"""The distributed backend: jobs/smoke.toml on a real two-worker Dask LocalCluster equals the local run.

The real cluster (two worker processes, each importing doa and building its loops) runs in the slow set; the
default run sends a small job through the same backend to an in-process two-worker cluster.
"""

from __future__ import annotations

import pandas as pd
import pytest
from typer.testing import CliRunner

from doa.cli.app import app
from doa.results.schema import read_results

from ..conftest import REPO


def _distributed():
    """The distributed package (part of the test extra; skipped only outside it), imported by the tests that
    use it: its import costs every xdist worker's collection ~0.7 s."""
    return pytest.importorskip("distributed")


def _built_loops() -> int:
    from doa.estimator import worker

    return len(worker._LOOPS)


def _same_rows(n: int) -> None:
    """``dask.parquet`` and ``local.parquet`` hold the same ``n`` rows (wall time aside) and configuration."""
    on_dask, local = read_results("dask.parquet"), read_results("local.parquet")
    assert len(local) == n
    pd.testing.assert_frame_equal(on_dask.drop(columns="wall_s"), local.drop(columns="wall_s"))
    assert on_dask.attrs["config_hash"] == local.attrs["config_hash"]


SMALL_JOB = """
[estimate]
plant = "mimo2x5"
faults = ["stuck"]
controllers = ["fca", "standard"]
rays = "grid:4"
tol = 1e-2
seed = 0
"""


def test_small_job_on_an_in_process_dask_cluster_equals_local(tmp_path, monkeypatch):
    distributed = _distributed()
    monkeypatch.chdir(tmp_path)
    (tmp_path / "job.toml").write_text(SMALL_JOB)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        res = CliRunner().invoke(app, ["run", "job.toml", "--quiet", "--no-figure", "--out", "dask.parquet",
                                       "--backend", "dask", "--scheduler", cluster.scheduler_address])
        assert res.exit_code == 0, res.output
        assert "8 rays computed" in res.output
        # the rays really ran as tasks on the cluster's workers
        assert sum(w.state.executed_count for w in cluster.workers.values()) >= 1
    res = CliRunner().invoke(app, ["run", "job.toml", "--quiet", "--no-figure", "--out", "local.parquet",
                                   "--jobs", "1"])
    assert res.exit_code == 0, res.output
    _same_rows(8)


# fast counterpart: test_small_job_on_an_in_process_dask_cluster_equals_local (the same backend, in-process)
@pytest.mark.slow
def test_smoke_job_on_a_local_dask_cluster_equals_local(tmp_path, monkeypatch):
    distributed = _distributed()
    monkeypatch.chdir(tmp_path)
    job = str(REPO / "jobs" / "smoke.toml")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        res = CliRunner().invoke(app, ["run", job, "--quiet", "--no-figure", "--out", "dask.parquet",
                                       "--backend", "dask",
                                       "--scheduler", cluster.scheduler_address])
        assert res.exit_code == 0, res.output
        with distributed.Client(cluster) as client:  # the rays really ran on the workers
            cached = client.run(_built_loops)
            assert len(cached) == 2 and all(v >= 1 for v in cached.values())  # both workers searched rays
    res = CliRunner().invoke(app, ["run", job, "--quiet", "--no-figure", "--out", "local.parquet",
                                   "--jobs", "2"])
    assert res.exit_code == 0, res.output
    _same_rows(48)


def test_dask_backend_without_scheduler_is_an_error(tmp_path, monkeypatch):
    _distributed()  # skipped without the backend, as the tests above
    monkeypatch.chdir(tmp_path)
    res = CliRunner().invoke(app, ["run", str(REPO / "jobs" / "smoke.toml"), "--backend", "dask"])
    assert res.exit_code == 2
    assert "needs a scheduler address" in res.output
