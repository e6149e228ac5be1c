"""The local worker pool started early (doa.pool): the search reuses warm workers; bad job files start none."""

from __future__ import annotations

import os

import numpy as np
import pytest
from joblib import Parallel, delayed

from doa import pool
from doa.batch import EstimateConfig, estimate


@pytest.fixture
def fresh_warm(monkeypatch):
    """A clean start-up record, so that this test's prestart is not a no-op after an earlier one."""
    monkeypatch.setattr(pool, "_WARM", {})
    return pool._WARM


def _pid(_):
    return os.getpid()


@pytest.mark.skipif(pool.cpu_count() < 2, reason="needs two CPUs for two workers")
def test_prestarted_workers_run_the_search(fresh_warm, tmp_path):
    pool.prestart(2)
    pool.wait_warm()
    assert "error" not in fresh_warm
    warm = set(fresh_warm["pids"])
    assert len(warm) >= 1 and os.getpid() not in warm
    df = estimate(EstimateConfig(plant="mimo2x5", faults=("stuck",), controllers=("fca",), rays="grid:4",
                                 jobs=2, out=str(tmp_path / "r.parquet")))
    assert len(df) == 4 and np.all(df.r_lo > 0)
    with pool.local_backend():  # the same reusable executor: its workers are the warm ones
        after = set(Parallel(n_jobs=2)(delayed(_pid)(i) for i in range(8)))
    assert after <= warm, (after, warm)


def test_the_warm_workers_import_the_estimator(fresh_warm):
    with pool.local_backend():
        mods = Parallel(n_jobs=2)(delayed(_imported)() for _ in range(2))
    for names in mods:  # a worker that ran warm_worker has every module of WORKER_MODULES
        assert set(pool.WORKER_MODULES) <= names


def _imported():
    import sys

    pool.warm_worker()
    return {m for m in pool.WORKER_MODULES if m in sys.modules}


def test_one_job_starts_no_pool(fresh_warm):
    pool.prestart(1)
    assert fresh_warm == {}


@pytest.mark.parametrize("text", [
    "[estimate\nplant = 1",                       # malformed TOML: the job reader reports it
    '[estimate]\njobs = "two"\n',                 # wrong type: the job reader names the field
    '[estimate]\nbackend = "dask"\n',             # not the local pool
    '[scenario]\nplant = "mimo2x5"\n',            # a kind whose runs do not use the pool
    '[estimate]\njobs = 2\n[sweep]\njobs = 2\n',  # two tables: the job reader refuses it
    '[estimate]\njobs = true\n',                  # a bool is not a worker count
])
def test_job_files_that_start_no_pool(fresh_warm, tmp_path, text):
    p = tmp_path / "job.toml"
    p.write_text(text)
    pool.prestart_job(p, None, None)
    assert fresh_warm == {}


def test_missing_job_file_starts_no_pool(fresh_warm, tmp_path):
    pool.prestart_job(tmp_path / "nope.toml", 2, None)
    assert fresh_warm == {}


@pytest.mark.skipif(pool.cpu_count() < 2, reason="needs two CPUs for two workers")
def test_an_estimate_job_file_starts_its_pool(fresh_warm, tmp_path):
    p = tmp_path / "job.toml"
    p.write_text('[estimate]\nplant = "mimo2x5"\njobs = 2\n')
    pool.prestart_job(p, None, None)
    pool.wait_warm()
    assert "error" not in fresh_warm and len(fresh_warm["pids"]) == 2
    fresh_warm.clear()
    pool.prestart_job(p, None, "dask")  # the command line's backend overrides the file's
    assert fresh_warm == {}
