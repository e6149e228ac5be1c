"""The output discipline (doa.core.outputs, doa.core.locking, doa.core.atomic) asked by every command.

Each test is one row of issue 23's tables: it failed on the code before the discipline and passes now.
"""

from __future__ import annotations

import os
import stat

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from doa.core.errors import CorruptResults, DoaError, JobError
from doa.core.locking import OutputBusy, lock_path, output_lock, verify_held
from doa.core.outputs import check_nesting, claim, env_number, out_path
from tests.cli_runner import cli_in as _cli

try:
    import fcntl
except ImportError:  # pragma: no cover
    fcntl = None

posix = pytest.mark.skipif(fcntl is None, reason="needs flock")




def _one_line_error(res, code=2):
    assert res.exit_code == code, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("doa: error:"), res.output
    return lines[0]


# ------------------------------------------------------------------------------------------ the lock


@posix
def test_a_symlinked_lock_path_is_refused_and_its_target_untouched(tmp_path):
    victim = tmp_path / "v.txt"
    victim.write_text("precious\n")
    (tmp_path / "r.parquet.lock").symlink_to(victim)
    with pytest.raises(JobError, match="symbolic link"):
        with output_lock(tmp_path / "r.parquet"):
            pass
    assert victim.read_text() == "precious\n"


@posix
def test_a_lock_file_deleted_mid_run_is_noticed_before_the_next_write(tmp_path):
    out = tmp_path / "r.parquet"
    with output_lock(out):
        lock_path(out).unlink()  # someone removes the lock file while this run holds it
        verify_held()  # nobody took it: this run takes it again and goes on
        assert lock_path(out).read_text().strip() == str(os.getpid())
        lock_path(out).unlink()
        fd = os.open(lock_path(out), os.O_RDWR | os.O_CREAT)  # a second run takes the new lock file
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        os.write(fd, b"4242\n")
        try:
            with pytest.raises(OutputBusy, match="was removed during this run.*PID 4242"):
                from doa.core.atomic import write_text

                write_text(out, "x")  # the atomic writer checks before renaming anything into place
            assert not out.exists()
        finally:
            os.close(fd)
    assert lock_path(out).exists(), "the lock file of the other run was removed"


@posix
def test_two_claims_on_one_output_the_second_is_refused(tmp_path):
    out = tmp_path / "sw.parquet"
    with claim(out, "sweep"):
        with pytest.raises(OutputBusy, match="being written by another doa run"):
            with claim(out, "sweep"):
                pass


@posix
def test_an_output_through_a_symlink_shares_the_lock_of_its_target(tmp_path):
    target = tmp_path / "a.parquet"
    link = tmp_path / "link.parquet"
    link.symlink_to(target)
    assert out_path(link).resolve() == target.resolve()
    with claim(target, "estimate"):
        with pytest.raises(OutputBusy):
            with claim(link, "estimate"):
                pass


# ------------------------------------------------------------------------------------------ --out rules


def test_a_text_file_a_fifo_and_a_device_are_not_replaced_by_simulate(tmp_path):
    notes = tmp_path / "notes.txt"
    notes.write_text("mine\n")
    line = _one_line_error(_cli(["simulate", "--steps", "5", "--no-figure", "--out", str(notes)], tmp_path))
    assert "refusing to replace" in line and "--force" in line
    assert notes.read_text() == "mine\n"
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    for target in (fifo, "/dev/null"):
        line = _one_line_error(_cli(["simulate", "--steps", "5", "--no-figure", "--force", "--out",
                                     str(target)], tmp_path))
        assert "not a regular file" in line
    assert stat.S_ISFIFO(os.stat(fifo).st_mode) and stat.S_ISCHR(os.stat("/dev/null").st_mode)
    assert not (tmp_path / "fifo.lock").exists()


def test_simulate_replaces_its_own_file_and_with_force_a_foreign_one(tmp_path):
    out = tmp_path / "s.parquet"
    for _ in range(2):
        res = _cli(["simulate", "--steps", "5", "--no-figure", "--out", str(out)], tmp_path)
        assert res.exit_code == 0, res.output
    notes = tmp_path / "notes.txt"
    notes.write_text("x")
    res = _cli(["simulate", "--steps", "5", "--no-figure", "--force", "--out", str(notes)], tmp_path)
    assert res.exit_code == 0, res.output
    assert pq.read_schema(notes).metadata[b"doa.kind"] == b"simulation"


def test_simulate_bounds_its_steps(tmp_path):
    line = _one_line_error(_cli(["simulate", "--steps", "1000000000", "--out", "s.parquet"], tmp_path))
    assert "above the limit" in line and not (tmp_path / "s.parquet").exists()


_SWEEP = """[sweep]
plant = "mimo2x5"
faults = ["stuck"]
controllers = ["fca"]
rays = "grid:4"
out = "sw.parquet"
[sweep.grid]
N = [5, 6]
"""


def test_a_sweep_onto_a_text_file_is_refused_before_it_runs(tmp_path):
    (tmp_path / "job.toml").write_text(_SWEEP)
    (tmp_path / "notes.txt").write_text("mine\n")
    line = _one_line_error(_cli(["run", "job.toml", "--out", "notes.txt"], tmp_path))
    assert "refusing to replace notes.txt" in line
    assert (tmp_path / "notes.txt").read_text() == "mine\n"
    assert not any(tmp_path.glob("notes.txt.*")), "a run started before the refusal"


@posix
def test_a_second_sweep_on_one_output_is_refused(tmp_path):
    (tmp_path / "job.toml").write_text(_SWEEP)
    with output_lock(tmp_path / "sw.parquet"):
        line = _one_line_error(_cli(["run", "job.toml"], tmp_path))
    assert "being written by another doa run" in line


@pytest.mark.parametrize("kind", ["scenario", "margin"])
def test_scenario_and_margin_outputs_cannot_escape_their_folder(tmp_path, kind):
    jobs = tmp_path / "work" / "jobs"
    jobs.mkdir(parents=True)
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    if kind == "scenario":
        text = ('[scenario]\nname = "s"\nplant = "mimo2x5"\nduration_s = 1.0\nout = "../../victim.txt"\n'
                '[[scenario.method]]\nkey = "fca"\nlabel = "FCA"\ncontroller = "fca"\nfault = "none"\n')
    else:
        text = ('[margin]\nname = "m"\nplant = "mimo2x5"\nx0 = [0.1' + ', 0.0' * 13 + ']\n'
                'out = "../../victim.txt"\n[[margin.scan]]\nname = "s"\nscalar = "x0_scale"\n'
                'conditions = [{ fault = "none" }]\n')
    (jobs / "j.toml").write_text(text)
    line = _one_line_error(_cli(["run", "jobs/j.toml"], tmp_path / "work"))
    assert "outside the job file's folder" in line, line
    assert victim.read_text() == "precious\n"


def test_margin_paths_resolve_against_the_job_file(tmp_path):
    from doa.margin.spec import parse_margin_job

    mine = tmp_path / "my-plants"
    mine.mkdir()
    from doa.plant.files import find_plant

    (mine / "two.toml").write_bytes(find_plant("mimo2x5").read_bytes())
    jobs = tmp_path / "jobs"
    jobs.mkdir()
    table = {"name": "m", "plant": "../my-plants/two.toml", "x0": [0.1] + [0.0] * 13,
             "out": "../results/m.parquet",
             "scan": [{"name": "s", "scalar": "x0_scale", "conditions": [{"fault": "none"}]}]}
    old = os.getcwd()
    os.chdir(tmp_path)
    try:
        job = parse_margin_job(table, jobs / "j.toml")
    finally:
        os.chdir(old)
    assert job.plant.path.endswith("my-plants/two.toml")
    assert (tmp_path / job.out).resolve() == (tmp_path / "results" / "m.parquet").resolve()


def test_a_null_byte_in_a_job_out_is_a_one_line_error(tmp_path):
    (tmp_path / "job.toml").write_text('[estimate]\nplant = "mimo2x5"\nrays = "grid:4"\nout = "a\\u0000b"\n')
    line = _one_line_error(_cli(["run", "job.toml"], tmp_path))
    assert "null byte" in line


# ------------------------------------------------------------------------------------------ reading


def test_files_nested_thousands_deep_are_a_one_line_error(tmp_path):
    deep = "[" * 5000 + "]" * 5000
    (tmp_path / "p.toml").write_text(f"name = \"p\"\nsampling_time = 0.1\nx = {deep}\n")
    (tmp_path / "j.toml").write_text(f"[estimate]\nplant = \"mimo2x5\"\nx = {deep}\n")
    assert "nested too deeply" in _one_line_error(_cli(["plant", "p.toml"], tmp_path))
    assert "nested too deeply" in _one_line_error(_cli(["run", "j.toml"], tmp_path))
    with pytest.raises(DoaError, match="nested deeper than 8"):
        check_nesting({"a": [[[[[[[[[[0]]]]]]]]]]}, "x", limit=8)


def test_a_boolean_in_a_plant_matrix_is_refused(tmp_path):
    from pathlib import Path

    from doa.plant.model import load_plant

    text = (Path(__file__).parents[1] / "plants" / "di1.toml").read_text()
    bad = text.replace("A = [[0.0, 1.0]", "A = [[true, 1.0]")
    assert bad != text
    (tmp_path / "b.toml").write_text(bad)
    with pytest.raises(DoaError, match="model.A"):
        load_plant(str(tmp_path / "b.toml"))


@pytest.mark.parametrize("var", ["DOA_FLUSH_SECONDS", "DOA_POOL_MIN_S"])
def test_environment_settings_are_validated_like_options(tmp_path, var):
    import subprocess
    import sys

    env = {**os.environ, var: "abc"}
    res = subprocess.run([sys.executable, "-m", "doa", "estimate", "--rays", "grid:4", "--no-figure"],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 2, res.stderr
    assert res.stderr.strip() == f"doa: error: environment variable {var}: got 'abc', expected a finite " \
                                 "number >= 0"
    os.environ.pop("DOA_TEST_UNSET", None)
    assert env_number("DOA_TEST_UNSET", 2.5) == 2.5


def test_an_empty_direction_file_is_refused(tmp_path):
    (tmp_path / "d.csv").write_text("")
    line = _one_line_error(_cli(["estimate", "--directions", "d.csv", "--no-figure"], tmp_path))
    assert "no directions" in line


def _simulation_file(tmp_path):
    res = _cli(["simulate", "--steps", "8", "--no-figure", "--out", "s.parquet"], tmp_path)
    assert res.exit_code == 0, res.output
    return tmp_path / "s.parquet"


def _flips(data: bytes, stride: int):
    for pos in range(0, len(data), stride):
        for bit in (0, 5):
            b = bytearray(data)
            b[pos] ^= 1 << bit
            yield bytes(b)


def _check_flips(path, reader, stride):
    """Every flipped copy is refused with a ResultsError or reads back the same values: never changed."""
    from doa.core.errors import ResultsError

    data = path.read_bytes()
    good = reader(path)
    tried = accepted_changed = 0
    for flipped in _flips(data, stride):
        path.write_bytes(flipped)
        tried += 1
        try:
            df = reader(path)
        except ResultsError:
            continue
        if not (df.columns.equals(good.columns) and df.equals(good)):
            accepted_changed += 1
    path.write_bytes(data)
    return tried, accepted_changed


def test_bit_flips_in_a_simulation_file_are_never_read_as_other_values(tmp_path):
    from doa.simulation.files import read_simulation

    path = _simulation_file(tmp_path)
    tried, bad = _check_flips(path, read_simulation, stride=max(1, path.stat().st_size // 150))
    assert tried > 200 and bad == 0


@pytest.mark.slow
def test_every_byte_of_a_simulation_file_flipped_is_never_read_as_other_values(tmp_path):
    from doa.simulation.files import read_simulation

    path = _simulation_file(tmp_path)
    tried, bad = _check_flips(path, read_simulation, stride=1)
    assert bad == 0


def _estimate_file(tmp_path):
    from doa import EstimateConfig, estimate

    out = tmp_path / "r.parquet"
    estimate(EstimateConfig(plant="mimo2x5", faults=("none",), rays="grid:4", jobs=1, out=str(out)))
    return out


def test_a_results_file_rewritten_with_its_metadata_kept_is_named_corrupt(tmp_path):
    from doa.results.schema import read_results

    out = _estimate_file(tmp_path)
    table = pq.read_table(out)
    swapped = table.set_column(table.schema.get_field_index("controller"), "controller",
                               pa.array(np.where(np.array(table["controller"].to_pylist()) == "fca",
                                                 "standard", "fca")))
    pq.write_table(swapped.replace_schema_metadata(table.schema.metadata), out)
    with pytest.raises(CorruptResults, match="rows were changed after it was written"):
        read_results(out)
    res = _cli(["summarize", str(out)], tmp_path)
    assert "rows were changed" in _one_line_error(res)


def test_a_margin_file_is_read_with_checksums_and_its_content_digest(tmp_path):
    from doa.margin.table import MARGIN_SCHEMA, margin_frame, read_margins, row_template

    class Scan:
        name, scalar, unit, point = "s", "x0_scale", "× x0", 1.0

    class Job:
        raw, plant = {"name": "m"}, None

    rows = [dict(row_template(Scan, "p", "none", "fca", "fca", "largest"), threshold=1.5, status="ok")]
    out = tmp_path / "m.parquet"
    margin_frame(rows, Job, out)
    table = pq.read_table(out)
    changed = table.set_column(table.schema.get_field_index("threshold"), "threshold", pa.array([2.5]))
    pq.write_table(changed.replace_schema_metadata(table.schema.metadata), out)
    with pytest.raises(CorruptResults, match="rows were changed"):
        read_margins(out)
    assert MARGIN_SCHEMA.names[0] == "margin"


# ------------------------------------------------------------------------------------------ signals


def test_a_signal_during_a_margin_job_stops_it_with_one_line(monkeypatch, tmp_path):
    """The logic of the slow test below, in process: a Stop inside the run becomes Interrupted (143)."""
    from doa.core.signals import Interrupted, Stop
    from doa.margin import job as mj

    def stopped(*a, **k):
        raise Stop(15)

    monkeypatch.setattr(mj, "run_margins", stopped)
    table = {"name": "m", "plant": "mimo2x5", "x0": [0.1] + [0.0] * 13, "out": "m.parquet",
             "scan": [{"name": "s", "scalar": "x0_scale", "conditions": [{"fault": "none"}]}]}
    monkeypatch.chdir(tmp_path)
    with pytest.raises(Interrupted) as err:
        mj.margin_job(table, tmp_path / "j.toml")
    assert err.value.exit_code == 143 and "margin job m stopped" in str(err.value)
    assert not (tmp_path / "m.parquet").exists() and not (tmp_path / "m.parquet.lock").exists()


def _children(pid):
    from pathlib import Path

    kids = set()
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            kids |= {int(c) for c in (task / "children").read_text().split()}
        except OSError:
            pass
    return kids


@pytest.mark.slow
@pytest.mark.skipif(not os.path.isdir("/proc"), reason="needs /proc to see the workers")
def test_sigterm_stops_doa_margin_and_its_workers(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    env = {**os.environ, "DOA_POOL_MIN_S": "0"}
    proc = subprocess.Popen([sys.executable, "-m", "doa", "margin", "margin-example1", "--quiet", "--out",
                             str(tmp_path / "m.parquet")], cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and len(_children(proc.pid)) < 2:
        assert proc.poll() is None, proc.stderr.read()
        time.sleep(0.1)
    workers = _children(proc.pid)
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert len(err.strip().splitlines()) == 1 and err.startswith("doa: interrupted"), err
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and any(os.path.exists(f"/proc/{w}") for w in workers):
        time.sleep(0.2)
    alive = [w for w in workers if os.path.exists(f"/proc/{w}")
             and open(f"/proc/{w}/stat").read().split(")")[1].split()[0] != "Z"]
    assert not alive, "workers outlived the interrupted margin job"
