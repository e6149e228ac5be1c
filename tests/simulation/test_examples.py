"""The scripts of examples/ run as a user runs them: a subprocess in an empty folder, exit code 0.

Each script checks its own results against theory or an independent computation and exits non-zero when a
check fails; these tests also check what it wrote.
"""

import os
import subprocess
import sys

import pandas as pd
import pytest

from ..conftest import REPO

EXAMPLES = REPO / "examples"


def _run(script: str, tmp_path) -> subprocess.CompletedProcess:
    out = tmp_path / "out"
    env = {**os.environ, "DOA_EXAMPLES_OUT": str(out)}
    env.pop("DOA_PLANTS", None)
    res = subprocess.run([sys.executable, str(EXAMPLES / script)], cwd=tmp_path, env=env, capture_output=True,
                         text=True, timeout=600)
    assert res.returncode == 0, f"{script} failed:\n{res.stdout}\n{res.stderr}"
    assert "checks passed" in res.stdout
    assert not (tmp_path / "results").exists()  # everything under DOA_EXAMPLES_OUT
    return res


def test_every_example_is_tested():
    """A new script in examples/ needs its test here."""
    tested = {"custom_plant_control.py", "sweep_pandas.py", "dask_cluster.py"}
    assert {p.name for p in EXAMPLES.glob("*.py")} == tested


# fast counterpart: tests/plant/test_plant_python.py (from_control, a Python plant's estimate)
@pytest.mark.slow
def test_custom_plant_from_python_control(tmp_path):
    """Plant.from_control, an estimate of both faults and its figures."""
    pytest.importorskip("control")
    _run("custom_plant_control.py", tmp_path)
    out = tmp_path / "out"
    df = pd.read_parquet(out / "unstable2x3.parquet")
    assert set(df.fault) == {"none", "stuck"} and len(df) == 2 * 2 * 16
    assert (out / "doa-unstable2x3-none.png").stat().st_size > 0
    assert (out / "doa-unstable2x3-stuck.png").stat().st_size > 0


# fast counterpart: tests/sweep/test_sweeps.py (sweep jobs), tests/sweep/test_figures.py
@pytest.mark.slow
def test_sweep_analysed_with_pandas(tmp_path):
    """A [sweep] job, a groupby table and a matplotlib figure from the results file."""
    res = _run("sweep_pandas.py", tmp_path)
    out = tmp_path / "out"
    df = pd.read_parquet(out / "stuck-position-sweep.parquet")
    assert sorted(df.stuck_position.unique()) == [-0.5, 0.0, 0.5] and len(df) == 3 * 2 * 8
    assert (out / "stuck-position-sweep.png").read_bytes()[:4] == b"\x89PNG"
    assert "area" in res.stdout and "stuck_position" in res.stdout


# fast counterpart: tests/estimator/test_dask.py::test_small_job_on_an_in_process_dask_cluster_equals_local
@pytest.mark.slow
def test_dask_local_cluster_equals_local(tmp_path):
    """An estimate on a two-worker LocalCluster gives the rows of a local run."""
    pytest.importorskip("distributed")
    res = _run("dask_cluster.py", tmp_path)
    out = tmp_path / "out"
    on_dask = pd.read_parquet(out / "dask-mimo2x5-stuck.parquet")
    local = pd.read_parquet(out / "local-mimo2x5-stuck.parquet")
    pd.testing.assert_frame_equal(on_dask.drop(columns="wall_s"), local.drop(columns="wall_s"))
    assert "identical rows on Dask" in res.stdout


# fast counterpart: test_sweep_job_reports_through_its_callback_and_prints_nothing (job-relative out)
@pytest.mark.slow
def test_sweep_example_with_its_default_relative_output(tmp_path):
    """As CI runs it: no DOA_EXAMPLES_OUT, output under results/examples/ of the working directory (the
    sweep's job-relative `out` must still land there)."""
    env = {k: v for k, v in os.environ.items() if k not in ("DOA_EXAMPLES_OUT", "DOA_PLANTS")}
    res = subprocess.run([sys.executable, str(EXAMPLES / "sweep_pandas.py")], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "results" / "examples" / "stuck-position-sweep.parquet").is_file()
