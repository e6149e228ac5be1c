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


def _executor_pids():
    from joblib.externals.loky import reusable_executor

    ex = reusable_executor._executor
    return ex, set(ex._processes) if ex is not None else set()


@pytest.mark.skipif(pool.cpu_count() < 2, reason="needs two CPUs for two workers")
def test_prestarted_workers_run_the_search(fresh_warm, tmp_path):
    pool.prestart(2)
    pool.wait_warm()
    assert "error" not in fresh_warm
    assert os.getpid() not in fresh_warm["pids"]
    ex, pids = _executor_pids()
    assert set(fresh_warm["pids"]) <= pids and len(pids) == 2
    df = estimate(EstimateConfig(plant="mimo2x5", faults=("stuck",), controllers=("fca",), rays="grid:4",
                                 jobs=2, out=str(tmp_path / "r.parquet")))
    assert len(df) == 4 and np.all(df.r_lo > 0)
    ex_after, pids_after = _executor_pids()
    assert ex_after is ex and pids_after == pids  # the search reused the started executor and its workers


def test_workers_import_the_estimator_as_they_start(fresh_warm):
    names = ("doa.config", "doa.worker", "scipy.optimize")

    def imported():  # pickled by value: unpickling it imports nothing of the estimator
        import sys

        return {m for m in names if m in sys.modules}

    with pool.local_backend():
        mods = Parallel(n_jobs=2)(delayed(imported)() for _ in range(4))
    assert set(names) == set(pool.WORKER_MODULES)
    for got in mods:  # imported by the initializer, before any task ran in the worker
        assert got == set(names)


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


def test_this_process_searches_while_the_pool_starts(fresh_warm, tmp_path, monkeypatch):
    """Rays searched here before the workers are ready give the rows of a one-process run (wall_s aside)."""
    import doa.batch as batch

    cfg = dict(plant="mimo2x5", faults=("none", "stuck"), controllers=("fca", "standard"), rays="grid:4")
    one = estimate(EstimateConfig(**cfg, jobs=1, out=str(tmp_path / "one.parquet")))
    calls = {"n": 0}

    def starting():  # the pool "starts" for the first 5 tasks: this process searches them
        calls["n"] += 1
        return calls["n"] <= 5

    monkeypatch.setattr(batch, "pool_starting", starting)
    seen = []
    monkeypatch.setattr(batch, "ray_row", _recording(batch.ray_row, seen))
    two = estimate(EstimateConfig(**cfg, jobs=2, out=str(tmp_path / "two.parquet")))
    assert seen.count(os.getpid()) == 5  # five rays here, the other eleven in the workers
    key = ["fault", "controller", "ray"]
    a = one.drop(columns="wall_s").sort_values(key).reset_index(drop=True)
    b = two.drop(columns="wall_s").sort_values(key).reset_index(drop=True)
    assert a.equals(b)


def _recording(fn, seen):
    def wrapped(est, task):
        seen.append(os.getpid())  # only calls made in this process are recorded (workers get the original)
        return fn(est, task)
    return wrapped
