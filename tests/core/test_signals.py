"""SIGTERM and Ctrl-C stop an estimate cleanly; workers do not outlive the process that dispatched to them."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from doa.results.schema import read_results

pytestmark = pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc to see the worker processes")

ARGS = ["estimate", "--plant", "mimo2x5", "--fault", "none", "--fault", "stuck", "--rays", "grid:16",
        "--jobs", "2", "--quiet", "--no-figure", "--out", "r.parquet"]


def _children(pid: int) -> set[int]:
    kids = set()
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            kids |= {int(c) for c in (task / "children").read_text().split()}
        except OSError:
            pass
    return kids


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[1].split()[0] != "Z"
    except OSError:
        return False


def _semaphores(pid: int) -> set[str]:
    """Named semaphores and memmapping folders loky and joblib created in /dev/shm for process ``pid``."""
    shm = Path("/dev/shm")
    if not shm.is_dir():
        return set()
    patterns = (f"sem.loky-{pid}-*", f"joblib_memmapping_folder_{pid}_*")
    return {p.name for pattern in patterns for p in shm.glob(pattern)}


def _sigint_default():
    """In the child before exec: SIGINT at its default, as a foreground job at a terminal has it.

    A process started with SIGINT ignored (a background job of a non-interactive shell, ``pytest ... &``)
    passes the ignored SIGINT on, and Python then installs no handler for it: the estimate ran to its end,
    exit 0 with nothing on stderr (the 1 in 21 failure of the SIGINT row).
    """
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start(tmp_path, rays: str = "grid:16"):
    env = {**os.environ, "DOA_FLUSH_SECONDS": "0.1", "DOA_POOL_MIN_S": "0"}  # workers, however small the run
    args = [a if a != "grid:16" else rays for a in ARGS]
    proc = subprocess.Popen([sys.executable, "-m", "doa", *args], cwd=tmp_path, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=_sigint_default)
    parts = tmp_path / "r.parquet.parts"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list(parts.rglob("part-*.parquet"))) < 2:
        assert proc.poll() is None, proc.stderr.read()
        time.sleep(0.05)
    return proc, parts


def _wait_gone(pids, seconds=15.0) -> set[int]:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline and any(_alive(p) for p in pids):
        time.sleep(0.1)
    return {p for p in pids if _alive(p)}


# SIGTERM runs in the slow set: SIGINT goes through the same handler (doa.core.signals.stop_on_signals)
@pytest.mark.parametrize("signum, code", [pytest.param(signal.SIGTERM, 143, marks=pytest.mark.slow),
                                          (signal.SIGINT, 130)])
def test_a_signal_flushes_finished_rows_stops_workers_and_says_how_far(tmp_path, signum, code):
    proc, parts = _start(tmp_path)
    workers = _children(proc.pid)
    assert workers, "no worker processes seen"
    proc.send_signal(signum)  # the main process only, as `kill PID` or a service manager does
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    stored = sum(pq.read_metadata(p).num_rows for p in parts.rglob("part-*.parquet"))
    assert err.strip().splitlines()[-1] == (f"doa: interrupted: {stored} of 64 rays stored; "
                                            "rerun the same command to finish")
    assert len(err.strip().splitlines()) == 1, err
    assert not _wait_gone(workers), "workers outlived the interrupted run"
    assert not _semaphores(proc.pid), "loky left semaphores or memmapping folders in /dev/shm"
    if signum == signal.SIGTERM:  # the rerun finishes from what was stored
        res = subprocess.run([sys.executable, "-m", "doa", *ARGS], cwd=tmp_path, capture_output=True,
                             text=True,
                             timeout=300)
        assert res.returncode == 0, res.stderr
        assert f"{64 - stored} rays computed" in res.stdout
        assert len(read_results(tmp_path / "r.parquet")) == 64


def _describe(pid: int) -> str:
    try:
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()[:120]
        state = Path(f"/proc/{pid}/stat").read_text().split(")")[1].split()[:2]
    except OSError:
        return f"{pid} (gone)"
    return f"{pid} state={state[0]} ppid={state[1]} {cmd}"


def test_workers_exit_when_their_parent_dies(tmp_path):
    proc, _ = _start(tmp_path, rays="grid:32")
    workers = _children(proc.pid)
    assert proc.poll() is None and workers, [_describe(p) for p in workers]
    proc.kill()  # SIGKILL to the main process alone: nothing of it runs any more
    proc.wait(timeout=30)  # (its pipes stay open while a worker lives)
    left = _wait_gone(workers, seconds=30.0)
    survivors = [_describe(p) for p in left]
    for pid in left:  # do not leave them behind if the test fails
        os.kill(pid, signal.SIGKILL)
    proc.stdout.close()
    proc.stderr.close()
    assert not left, f"workers outlived their parent: {survivors}"


def test_workers_exit_when_their_parent_dies_while_they_boot(tmp_path):
    """The parent dies as soon as its workers exist, before they have booted: they exit all the same."""
    env = {**os.environ, "DOA_POOL_MIN_S": "0"}
    args = [a if a != "grid:16" else "grid:64" for a in ARGS]
    proc = subprocess.Popen([sys.executable, "-m", "doa", *args], cwd=tmp_path, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline, workers = time.monotonic() + 120, set()
    while time.monotonic() < deadline and not workers and proc.poll() is None:
        workers = {p for p in _children(proc.pid) if "loky" in _describe(p).lower()}
        time.sleep(0.005)
    assert workers, "no worker processes seen"
    time.sleep(0.1)  # the workers exist but have not run their initializer yet (0.05-0.3 s hit that)
    proc.kill()
    proc.wait(timeout=30)
    left = _wait_gone(workers, seconds=30.0)
    survivors = [_describe(p) for p in left]
    for pid in left:
        os.kill(pid, signal.SIGKILL)
    assert not left, f"workers outlived their parent: {survivors}"
