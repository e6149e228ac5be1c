"""Crash safety: a `doa run` killed with SIGKILL leaves no corrupt file; the rerun computes only what is
missing."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pandas as pd
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from doa import EstimateConfig, estimate
from doa.cli.app import app
from doa.results.schema import read_results

JOB = """
[estimate]
plant = "mimo2x5"
faults = ["none", "tighter", "stuck"]
controllers = ["fca", "standard"]
rays = "grid:4"
tol = 1e-3
jobs = 1
out = "results/kill.parquet"
"""


# fast counterparts: test_a_truncated_part_file_is_moved_aside_and_its_rays_searched_again of
# tests/estimator/test_reliability.py (a resumed run equals the uninterrupted one) and the SIGINT row of
# test_a_signal_flushes_finished_rows_stops_workers_and_says_how_far in tests/core/test_signals.py (a real
# process stopped mid-run, every part file it left readable)
@pytest.mark.slow
@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs SIGKILL")
def test_kill_and_resume_equals_uninterrupted(tmp_path, monkeypatch):
    """The killed run is a real process (SIGKILL to its process group); the rerun runs in-process."""
    (tmp_path / "job.toml").write_text(JOB)
    parts = tmp_path / "results" / "kill.parquet.parts"
    env = {**os.environ, "DOA_FLUSH_SECONDS": "0.1"}  # a part file every tenth of a second
    proc = subprocess.Popen([sys.executable, "-m", "doa", "run", "job.toml", "--quiet", "--no-figure"],
                            cwd=tmp_path, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list(parts.rglob("part-*.parquet"))) < 2:
        assert proc.poll() is None, proc.stderr.read().decode()
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the run and its workers, mid-way
    proc.wait()
    written = list(parts.rglob("part-*.parquet"))
    assert written, "the run was killed before it wrote anything"
    assert not (tmp_path / "results" / "kill.parquet").exists()
    done_before = sum(pq.read_metadata(p).num_rows for p in written)  # every part file is readable
    assert 0 < done_before < 24

    monkeypatch.chdir(tmp_path)
    res = CliRunner().invoke(app, ["run", "job.toml", "--quiet", "--no-figure"])
    assert res.exit_code == 0, res.output
    assert f"{24 - done_before} rays computed" in res.stdout
    assert not parts.exists()  # merged and cleaned up
    resumed = read_results(tmp_path / "results" / "kill.parquet")

    fresh = estimate(EstimateConfig(plant="mimo2x5", faults=("none", "tighter", "stuck"), rays="grid:4",
                                    tol=1e-3, jobs=2, out=str(tmp_path / "fresh.parquet")))
    pd.testing.assert_frame_equal(resumed.drop(columns="wall_s"), fresh.drop(columns="wall_s"))
    assert resumed.attrs["config_hash"] == fresh.attrs["config_hash"]


def test_changed_configuration_does_not_reuse_rows(tmp_path):
    out = str(tmp_path / "r.parquet")
    a = estimate(EstimateConfig(plant="mimo2x5", faults=("stuck",), rays="grid:4", tol=1e-2, jobs=1, out=out))
    b = estimate(EstimateConfig(plant="mimo2x5", faults=("stuck",), rays="grid:4", tol=1e-3, jobs=1, out=out))
    assert b.attrs["computed"] == 8 and b.attrs["replaced"] == a.attrs["config_hash"]
    assert b.attrs["config"]["tol"] == 1e-3
    assert (b.r_hi - b.r_lo <= 1e-3 * b.r_hi).all()


def test_changed_plant_file_does_not_reuse_rows(tmp_path):
    from ..conftest import REPO

    plant = tmp_path / "m.toml"
    plant.write_text((REPO / "plants" / "mimo2x5.toml").read_text())
    out = str(tmp_path / "r.parquet")
    cfg = EstimateConfig(plant=str(plant), faults=("stuck",), rays="grid:4", tol=1e-2, jobs=1, out=out)
    a = estimate(cfg)
    assert estimate(cfg).attrs["computed"] == 0
    plant.write_text(plant.read_text().replace("position = 0.5", "position = 0.25"))
    b = estimate(cfg)
    assert b.attrs["computed"] == 8 and b.attrs["plant_hash"] != a.attrs["plant_hash"]
