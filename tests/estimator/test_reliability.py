"""Issue 13: no silent loss, no silent misconfiguration (one writer, verified rows, safe outputs, limits)."""

from __future__ import annotations

import itertools
import os
import pickle
import threading
import tracemalloc
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from doa import EstimateConfig, estimate
from doa.cli.app import app
from doa.core.errors import JobError, ResultsError
from doa.core.locking import OutputBusy, output_lock
from doa.estimator import worker
from doa.estimator.batch import BELIEF_COLUMNS, estimate_metadata
from doa.estimator.config import cpu_count, resolve
from doa.estimator.store import PartStore
from doa.results.schema import read_results, schema

TINY = dict(plant="mimo2x5", faults=("stuck",), controllers=("fca",), rays="grid:4", tol=0.1, jobs=1)


def tiny(out, **kw) -> EstimateConfig:
    return EstimateConfig(**{**TINY, **kw, "out": str(out)})


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The tiny estimate, uninterrupted, in its own folder."""
    return estimate(tiny(tmp_path_factory.mktemp("ref") / "ref.parquet"))


def same_rows(a: pd.DataFrame, b: pd.DataFrame) -> None:
    pd.testing.assert_frame_equal(a.drop(columns="wall_s").reset_index(drop=True),
                                  b.drop(columns="wall_s").reset_index(drop=True))


# ---------------------------------------------------------------------------------------- one writer


def test_two_writers_on_one_output_never_lose_a_row(tmp_path, reference):
    """Twenty times, two estimates start together on one output: one writes, the other is refused."""
    busy = 0
    for i in range(20):
        out = tmp_path / f"r{i}.parquet"
        gate, outcomes = threading.Barrier(2), []

        def writer(gate=gate, outcomes=outcomes, out=out):
            gate.wait()
            try:
                outcomes.append(len(estimate(tiny(out))))
            except OutputBusy as exc:
                outcomes.append(str(exc))

        threads = [threading.Thread(target=writer) for _ in range(2)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert 4 in outcomes, outcomes  # at least one writer finished, with every row
        busy += sum(isinstance(o, str) for o in outcomes)
        assert all(o == 4 or "is being written by another doa run (PID" in o for o in outcomes), outcomes
        same_rows(read_results(out), reference)
        assert not (tmp_path / f"r{i}.parquet.parts").exists()
        assert not (tmp_path / f"r{i}.parquet.lock").exists()
    assert busy >= 1  # the runs really overlapped


def test_a_second_run_names_the_holder_and_exits_2(tmp_path):
    out = tmp_path / "held.parquet"
    with output_lock(out):
        res = CliRunner().invoke(app, ["estimate", "--rays", "grid:4", "--jobs", "1", "--quiet",
                                       "--no-figure",
                                       "--out", str(out)])
    assert res.exit_code == 2
    assert f"is being written by another doa run (PID {os.getpid()}" in res.output
    assert len(res.output.strip().splitlines()) == 1
    with output_lock(out):  # released (and the stale lock file gone) after the block
        pass


def test_part_file_names_are_unique_per_process(tmp_path, reference):
    est = resolve(tiny(tmp_path / "p.parquet"))
    meta = estimate_metadata(est)
    rows = reference.to_dict("records")
    a = PartStore(est, tmp_path / "p.parquet", schema(14, 2, BELIEF_COLUMNS), meta, print)
    b = PartStore(est, tmp_path / "p.parquet", schema(14, 2, BELIEF_COLUMNS), meta, print)
    a.write_part(rows[:2])
    b.write_part(rows[2:])
    parts = sorted(a.parts.glob("part-*.parquet"))
    assert len(parts) == 2 and a.prefix != b.prefix and str(os.getpid()) in a.prefix


def test_a_short_result_is_never_written_as_final(tmp_path, reference):
    est = resolve(tiny(tmp_path / "s.parquet"))
    store = PartStore(est, tmp_path / "s.parquet", schema(14, 2, BELIEF_COLUMNS),
                      {"config_hash": est.config_hash}, print)
    with pytest.raises(ResultsError, match="refusing to write a short result: 3 of 4"):
        store.finish(reference.iloc[:3])
    with pytest.raises(ResultsError, match="refusing to write a short result"):
        store.finish(pd.concat([reference.iloc[:3], reference.iloc[:1]]))  # 4 rows, one key twice
    assert not (tmp_path / "s.parquet").exists()


# ---------------------------------------------------------------------------------------- verified rows


def _parts_of(cfg: EstimateConfig, reference: pd.DataFrame, split=2) -> list[Path]:
    """Store the reference rows as part files of ``cfg`` (what a killed run leaves)."""
    est = resolve(cfg)
    store = PartStore(est, cfg.out_path(), schema(14, 2, BELIEF_COLUMNS), estimate_metadata(est), print)
    rows = reference.to_dict("records")
    for i in range(0, len(rows), split):
        store.write_part(rows[i:i + split])
    return sorted(store.parts.glob("part-*.parquet"))


def test_a_truncated_part_file_is_moved_aside_and_its_rays_searched_again(tmp_path, reference):
    cfg = tiny(tmp_path / "t.parquet")
    first, second = _parts_of(cfg, reference)
    second.write_bytes(second.read_bytes()[:-100])
    notes = []
    df = estimate(cfg, notes=notes.append)
    same_rows(df, reference)
    assert df.attrs["computed"] == 2
    assert len(notes) == 1 and str(second) in notes[0] and "moved aside" in notes[0]
    assert len(list((tmp_path / "t.parquet.bad").iterdir())) == 1


@pytest.mark.parametrize("change, problem", [
    (lambda df: df.assign(r_lo=np.where(df.index == 0, np.nan, df.r_lo)), "r_lo is not a finite radius"),
    (lambda df: df.assign(r_lo=np.where(df.index == 1, df.r_hi * 1.5, df.r_lo)), "r_lo > r_hi"),
    (lambda df: df.assign(d_3=df.d_3 + 1e-3), "d is not a unit vector"),
    (lambda df: df.assign(y_1=df.y_1 * (1 + 1e-6)), "y is not C x"),
])
def test_a_flipped_number_the_checksum_cannot_see_is_found(tmp_path, reference, change, problem):
    """Rows rewritten with valid checksums (what snappy and CRC pass): the consistency check finds them."""
    cfg = tiny(tmp_path / "f.parquet")
    first, _ = _parts_of(cfg, reference)
    table = pq.read_table(first)
    bad = pa.Table.from_pandas(change(table.to_pandas()), schema=table.schema, preserve_index=False)
    pq.write_table(bad, first, write_page_checksum=True)
    with pytest.raises(ResultsError, match=problem):
        read_results(first)
    notes = []
    df = estimate(cfg, notes=notes.append)
    same_rows(df, reference)
    assert df.attrs["computed"] == 2 and problem in notes[0]


def test_read_verifies_page_checksums(tmp_path, reference):
    path = Path(reference.attrs["path"])
    data = bytearray(path.read_bytes())
    col = pq.ParquetFile(path).metadata.row_group(0).column(5)  # r_lo: flip the last byte of its data page
    data[(col.dictionary_page_offset or col.data_page_offset) + col.total_compressed_size - 1] ^= 0x10
    bad = tmp_path / "flipped.parquet"
    bad.write_bytes(bytes(data))
    with pytest.raises(ResultsError, match=f"{bad}: unreadable results file"):
        read_results(bad)


# ---------------------------------------------------------------------------------------- safe outputs


def test_out_refuses_a_file_that_is_not_an_estimate_unless_forced(tmp_path, reference):
    notes = tmp_path / "notes.parquet"
    notes.write_text("precious")
    with pytest.raises(JobError, match=f"refusing to replace {notes}: not a Parquet file"):
        estimate(tiny(notes))
    assert notes.read_text() == "precious"
    df = estimate(tiny(notes, force=True))
    assert df.attrs["replaced"] == "not a doa estimate results file"
    same_rows(df, reference)


def test_results_files_get_the_umask_permissions(tmp_path):
    old = os.umask(0o027)
    try:
        estimate(tiny(tmp_path / "u.parquet"))
    finally:
        os.umask(old)
    assert (tmp_path / "u.parquet").stat().st_mode & 0o777 == 0o640


def test_job_paths_are_relative_to_the_job_file(tmp_path, monkeypatch):
    jobdir = tmp_path / "jobs"
    jobdir.mkdir()
    (jobdir / "dirs.csv").write_text("1," + ",".join(["0"] * 13) + "\n")
    (jobdir / "j.toml").write_text('[estimate]\nplant = "mimo2x5"\nfaults = ["stuck"]\n'
                                   'controllers = ["fca"]\ndirections = "dirs.csv"\ntol = 0.1\njobs = 1\n'
                                   'out = "out/r.parquet"\n')
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    res = CliRunner().invoke(app, ["run", str(jobdir / "j.toml"), "--quiet"])
    assert res.exit_code == 0, res.output
    assert len(read_results(jobdir / "out" / "r.parquet")) == 1 and not (elsewhere / "out").exists()
    # outside the job's folder and the working directory: only from the command line
    (jobdir / "k.toml").write_text('[estimate]\nplant = "mimo2x5"\nout = "../../x.parquet"\n')
    res = CliRunner().invoke(app, ["run", str(jobdir / "k.toml"), "--quiet"])
    assert res.exit_code == 2 and "outside the job file's folder" in res.output


def test_the_directions_error_never_echoes_the_file(tmp_path):
    secret = tmp_path / "passwd.csv"
    secret.write_text("root:x:0:0:root:/root:/bin/bash\ndaemon:x:1:1::/usr/sbin:/usr/sbin/nologin\n")
    res = CliRunner().invoke(app, ["estimate", "--directions", str(secret), "--quiet", "--no-figure",
                                   "--out", str(tmp_path / "r.parquet")])
    assert res.exit_code == 2 and "root" not in res.output.replace(str(tmp_path),
                                                                   "") and "bash" not in res.output


def test_directions_of_1e300_are_the_same_rays(tmp_path):
    d = np.zeros(14)
    d[0], d[4] = 3.0, 4.0
    small, huge = tmp_path / "small.csv", tmp_path / "huge.csv"
    np.savetxt(small, d[None], delimiter=",")
    np.savetxt(huge, 1e300 * d[None], delimiter=",")
    a = estimate(tiny(tmp_path / "a.parquet", directions=str(small)))
    b = estimate(tiny(tmp_path / "b.parquet", directions=str(huge)))
    assert b.status.iloc[0] != "capped" and b.d_0.iloc[0] == pytest.approx(0.6, rel=1e-15)
    same_rows(a, b)


# ---------------------------------------------------------------------------------------- resources


def test_jobs_above_the_cpus_are_clamped_with_a_note(tmp_path):
    est = resolve(tiny(tmp_path / "j.parquet", jobs=1000))
    assert est.jobs == cpu_count()
    n = cpu_count()
    assert est.notes == (f"--jobs 1000 is above the {n} CPUs available: using {n} workers",)


def test_rays_are_generated_lazily(tmp_path):
    """Two million rays (with --force): resolving and starting the dispatch holds a few MB, not 224."""
    tracemalloc.start()
    try:
        est = resolve(tiny(tmp_path / "big.parquet", rays="grid:2000000", force=True))
        first = list(itertools.islice(est.tasks(), 100))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert est.n_tasks == 2_000_000 and len(first) == 100
    assert peak < 40e6, peak  # the directions alone would be 2e6 x 14 x 8 bytes = 224 MB


def test_tasks_go_largest_first(tmp_path):
    est = resolve(tiny(tmp_path / "o.parquet", controllers=("fca", "standard"), faults=("none", "stuck")))
    order = [(t.controller, t.fault, t.ray) for t in est.tasks()]
    assert order == [(c, f, i) for c in ("standard", "fca") for f in ("none", "stuck") for i in range(4)]
    assert ("standard", "none", 1) not in [(t.controller, t.fault, t.ray) for t in
                                           est.tasks(skip={("none", "standard", 1)})]


def test_the_eta_weighs_the_controllers_costs(monkeypatch):
    """Standard's rays (cost 2.6) go first: after them the ETA is the cheap rays' share, not half the run."""
    from doa.cli import display

    clock = [0.0]
    monkeypatch.setattr(display.time, "monotonic", lambda: clock[0])
    plain = display.PlainProgress()
    plain.work(0.0, 5 * 2.6 + 5 * 1.0)
    assert plain.line(0, 10) is not None
    clock[0] = 13.0  # five standard rays in 13 s: 1 cost unit per second
    plain.work(5 * 2.6, 18.0)
    assert plain.eta(5,
                     10) == pytest.approx(5.0)  # five fca rays of cost 1 left (a count rate would say 13 s)
    assert "ETA 5 s" in plain.line(5, 10)


# ---------------------------------------------------------------------------------------- one object


def test_the_resolved_estimate_reaches_the_worker_whole(tmp_path):
    dirs = tmp_path / "dirs.csv"
    np.savetxt(dirs, np.eye(14)[:3], delimiter=",")
    est = resolve(tiny(tmp_path / "w.parquet", directions=str(dirs)))
    task = next(est.tasks())
    shipped = pickle.loads(pickle.dumps(est))
    assert shipped.rays.rows is None and est.rays.rows.shape == (3, 14)  # the rows travel with the tasks
    here, there = worker.ray_row(est, task), worker.ray_row(shipped, task)
    assert pd.Series(here).drop("wall_s").equals(pd.Series(there).drop("wall_s"))


def test_each_closed_loop_is_built_once_per_run(tmp_path):
    worker._LOOPS.clear()
    before = worker.BUILT["loops"]
    estimate(tiny(tmp_path / "b.parquet", faults=("none", "tighter", "stuck"), controllers=("fca",
                                                                                            "standard")))
    assert worker.BUILT["loops"] - before == 6  # validation and the in-process worker share them
