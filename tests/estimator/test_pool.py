"""The local worker pool started early (doa.estimator.pool): the search reuses warm workers.

Bad job files start none.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from joblib import Parallel, delayed

from doa.estimator import pool
from doa.estimator.batch import EstimateConfig, estimate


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
    names = ("doa.estimator.config", "doa.estimator.worker")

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


def test_this_process_searches_while_the_pool_starts(fresh_warm, tmp_path, monkeypatch):
    """Rays searched here before the workers are ready give the rows of a one-process run (wall_s aside)."""
    import doa.estimator.batch as batch

    cfg = dict(plant="mimo2x5", faults=("none", "stuck"), controllers=("fca", "standard"), rays="grid:4")
    one = estimate(EstimateConfig(**cfg, jobs=1, out=str(tmp_path / "one.parquet")))
    calls = {"n": 0}

    def starting():  # the pool "starts" for the first 5 tasks: this process searches them
        calls["n"] += 1
        return calls["n"] <= 5

    monkeypatch.setattr(batch, "POOL_MIN_S", 0.0)  # the pool is started at once, whatever the work
    monkeypatch.setattr(batch, "pool_starting", starting)
    seen = []
    monkeypatch.setattr(batch, "ray_row", _recording(batch.ray_row, seen))
    two = estimate(EstimateConfig(**cfg, jobs=2, out=str(tmp_path / "two.parquet")))
    assert seen.count(os.getpid()) == 5  # five rays here, the other eleven in the workers
    key = ["fault", "controller", "ray"]
    a = one.drop(columns="wall_s").sort_values(key).reset_index(drop=True)
    b = two.drop(columns="wall_s").sort_values(key).reset_index(drop=True)
    assert a.equals(b)


CFG = dict(plant="mimo2x5", faults=("stuck",), controllers=("fca", "standard"), rays="grid:4")


def _rows(df):
    key = ["fault", "controller", "ray"]
    return df.drop(columns="wall_s").sort_values(key).reset_index(drop=True)


def test_small_estimates_stay_in_this_process(fresh_warm, tmp_path, monkeypatch):
    """Eight rays (well under POOL_MIN_S of work) are all searched here: no pool is started for them."""
    import doa.estimator.batch as batch

    one = estimate(EstimateConfig(**CFG, jobs=1, out=str(tmp_path / "one.parquet")))
    seen = []
    monkeypatch.setattr(batch, "ray_row", _recording(batch.ray_row, seen))
    two = estimate(EstimateConfig(**CFG, jobs=2, out=str(tmp_path / "two.parquet")))
    assert seen == [os.getpid()] * 8 and fresh_warm == {}
    assert _rows(one).equals(_rows(two))


@pytest.mark.skipif(pool.cpu_count() < 2, reason="needs two CPUs for two workers")
def test_the_probe_starts_the_pool_when_the_work_left_is_large(fresh_warm, tmp_path, monkeypatch):
    import doa.estimator.batch as batch

    one = estimate(EstimateConfig(**CFG, jobs=1, out=str(tmp_path / "one.parquet")))
    monkeypatch.setattr(batch, "PROBE_S", 0.0)  # decide after the first ray ...
    monkeypatch.setattr(batch, "POOL_MIN_S", 1e-9)  # ... that the seven left are worth a pool
    monkeypatch.setattr(batch, "SHARE_MIN", 0.0)  # ... however busy the machine running the tests
    two = estimate(EstimateConfig(**CFG, jobs=2, out=str(tmp_path / "two.parquet")))
    assert fresh_warm.get("thread") is not None and "error" not in fresh_warm
    assert _rows(one).equals(_rows(two))


def test_a_busy_machine_starts_no_pool(fresh_warm, tmp_path, monkeypatch):
    """Below SHARE_MIN of a core (here: any share) the work left, however large, is searched here."""
    import doa.estimator.batch as batch

    monkeypatch.setattr(batch, "PROBE_S", 0.0)
    monkeypatch.setattr(batch, "POOL_MIN_S", 1e-9)  # the work left is always worth a pool ...
    monkeypatch.setattr(batch, "SHARE_MIN", math.inf)  # ... but this process never gets enough of a core
    seen = []
    monkeypatch.setattr(batch, "ray_row", _recording(batch.ray_row, seen))
    estimate(EstimateConfig(**CFG, jobs=2, out=str(tmp_path / "two.parquet")))
    assert seen == [os.getpid()] * 8 and fresh_warm == {}


def _recording(fn, seen):
    def wrapped(est, task):
        seen.append(os.getpid())  # only calls made in this process are recorded (workers get the original)
        return fn(est, task)
    return wrapped


def _doa(args, cwd):
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "doa", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=300)


def test_the_command_ends_with_its_status_and_all_its_output(tmp_path):
    ok = _doa(["plants"], tmp_path)
    assert ok.returncode == 0 and "mimo2x5" in ok.stdout and ok.stdout.endswith("\n")
    bad = _doa(["estimate", "--plant", "no-such-plant"], tmp_path)
    assert bad.returncode == 2 and bad.stderr.startswith("doa: error:") and bad.stderr.count("\n") == 1


@pytest.mark.skipif(pool.cpu_count() < 2, reason="needs two CPUs for two workers")
def test_a_pool_run_ends_without_leaking_its_temporary_resources(tmp_path, monkeypatch):
    """Only this run's own /dev/shm entries are checked (their names carry its PID): other programs on the
    machine may use joblib too, and their memmapping folders come and go meanwhile."""
    import subprocess
    import sys
    from pathlib import Path

    shm = Path("/dev/shm")
    monkeypatch.setenv("DOA_POOL_MIN_S", "0")  # start the workers at once, whatever the work
    args = ["estimate", "--plant", "mimo2x5", "--fault", "stuck", "--rays", "grid:8", "--jobs", "2",
            "--no-figure", "--quiet", "--out", str(tmp_path / "r.parquet")]
    proc = subprocess.Popen([sys.executable, "-m", "doa", *args], cwd=tmp_path, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert "leaked" not in err and "Warning" not in err, err
    own = (f"joblib_memmapping_folder_{proc.pid}_*", f"sem.loky-{proc.pid}-*")
    left = [p.name for pattern in own for p in shm.glob(pattern)] if shm.is_dir() else []
    assert not left, left
    assert len(pd_read(tmp_path / "r.parquet")) == 16


def pd_read(p):
    import pandas as pd

    return pd.read_parquet(p)


def test_a_worker_whose_dispatcher_is_already_gone_exits_at_once(tmp_path):
    """A worker booting after its dispatcher was killed: told the dead PID, it exits (status 1)."""
    import subprocess
    import sys
    import time

    code = ("import os, time; from doa.estimator.pool import watch_parent; "
            "watch_parent(parent=os.getppid() + 10**6); time.sleep(30)")  # no process has that PID
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, timeout=60)
    assert proc.returncode == 1 and time.monotonic() - t0 < 20
