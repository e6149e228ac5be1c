"""The local worker pool: joblib's loky processes, each watching its parent, started early when asked.

A loky worker is a fresh Python process: before its first ray it imports numpy, scipy, piqp and the
estimator (about 0.7 s on the 2-core development machine).  :func:`prestart` starts the pool and has every
worker do those imports while this process is still importing and resolving its own work; the search's
``Parallel`` then reuses the same (reusable) executor, whose arguments :func:`local_backend` keeps identical.
Each worker imports those modules as it starts (:func:`start_worker`, loky's initializer), so a worker is
warm before its first task whether or not the pool was started early.
The pool is the one joblib's ``parallel_config(backend="loky")`` makes: no scheduler of our own.

This module imports only the standard library and joblib, so the CLI can start the pool before it imports
the rest of the package.
"""

from __future__ import annotations

import os
import threading
import time

_WATCH: dict = {}
_WARM: dict = {}

# what a worker imports before its first ray: the estimator's modules and scipy.optimize (the NCR's LPs)
WORKER_MODULES = ("doa.config", "doa.worker", "scipy.optimize")


def watch_parent(interval: float = 1.0) -> None:
    """In a worker process: exit as soon as its parent process is gone (start once per process)."""
    if _WATCH.get("pid") == os.getpid():
        return
    _WATCH["pid"] = os.getpid()
    parent = os.getppid()

    def watch():
        while True:
            time.sleep(interval)
            if os.getppid() != parent:  # reparented: the dispatching process died
                os._exit(1)

    threading.Thread(target=watch, name="doa-parent-watch", daemon=True).start()


def start_worker() -> None:
    """Start a worker process (loky's initializer): watch the parent, import the estimator's modules."""
    import importlib

    watch_parent()
    for name in WORKER_MODULES:
        importlib.import_module(name)


def local_backend():
    """Return joblib's local process pool, every worker started by :func:`start_worker`."""
    from joblib import parallel_config

    return parallel_config(backend="loky", initializer=start_worker)


def _worker_pid() -> int:
    return os.getpid()


def cpu_count() -> int:
    """Return the CPUs this process may use (its affinity set where the platform tells)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def worker_count(jobs: int) -> int:
    """Return the local worker count for ``jobs``, clamped as the estimate clamps it (to the CPUs)."""
    return max(1, min(int(jobs), cpu_count()))


def prestart(jobs: int, backend: str = "loky") -> None:
    """Start ``jobs`` local workers in the background and have each import the estimator.

    A no-op for one worker, a backend other than ``"loky"``, or a second call in one process.

    Returns at once; :func:`wait_warm` joins the start-up before a search uses the pool.
    """
    if backend != "loky" or type(jobs) is not int:
        return
    n = worker_count(jobs)
    if n < 2 or _WARM.get("thread") is not None:
        return

    def run():
        from joblib import Parallel, delayed

        try:
            with local_backend():
                _WARM["pids"] = Parallel(n_jobs=n)(delayed(_worker_pid)() for _ in range(n))
        except Exception as exc:  # noqa: BLE001  (a failed warm-up only loses the head start; the search reports)
            _WARM["error"] = repr(exc)

    thread = threading.Thread(target=run, name="doa-pool-start", daemon=True)
    _WARM["thread"] = thread
    thread.start()


def prestart_job(path, jobs: int | None, backend: str | None) -> None:
    """Start the workers of an estimate or sweep job file early (command-line ``jobs``/``backend`` first).

    Only a readable file with one ``[estimate]`` or ``[sweep]`` table and a well-typed worker count starts a
    pool; everything else is left to the job reader, which names what is wrong.
    """
    import tomllib

    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except (OSError, ValueError):  # missing, unreadable or malformed: the job reader reports it
        return
    tables = [v for k, v in data.items() if k in ("estimate", "sweep") and isinstance(v, dict)]
    if len(tables) != 1 or len(data) != 1:
        return
    table = tables[0]
    prestart(jobs if jobs is not None else table.get("jobs", 2), backend or table.get("backend", "loky"))


def pool_starting() -> bool:
    """Return whether a :func:`prestart` is still under way (its workers importing)."""
    thread = _WARM.get("thread")
    return thread is not None and thread.is_alive()


def wait_warm() -> None:
    """Wait for a :func:`prestart` in progress to finish (the search then reuses its workers)."""
    thread = _WARM.get("thread")
    if thread is not None:
        thread.join()
