"""The local worker pool: joblib's loky processes, each watching its parent and importing the estimator.

A loky worker is a fresh Python process: before its first ray it imports numpy, scipy, piqp and the
estimator (about 0.7 s of CPU on the 2-core development machine), as loky's initializer
(:func:`start_worker`).  :func:`prestart` starts the pool in the background, so that the estimating
process goes on searching rays itself while its workers import (``doa.estimator.batch``); the search's
``Parallel`` then reuses the same reusable executor, whose arguments :func:`local_backend` keeps identical.
The pool is
the one joblib's ``parallel_config(backend="loky")`` makes: no scheduler of our own.

:func:`end_process` ends a finished command without the interpreter's teardown (~0.5 s).  This module
imports only the standard library (joblib when a pool is used).
"""

from __future__ import annotations

import os
import threading
import time

_WATCH: dict = {}
_WARM: dict = {}

# what a worker imports before its first ray: the estimator's modules (the allocator regions' supports no
# longer need scipy.optimize: doa.controllers.allocation.Polytope.support enumerates their vertices)
WORKER_MODULES = ("doa.estimator.config", "doa.estimator.worker")


def watch_parent(parent: int | None = None, interval: float = 1.0) -> None:
    """In a worker process: exit as soon as ``parent`` (default: the current parent) is gone; start once.

    A pool's workers are told the dispatching process's PID (:func:`start_worker`): one that boots after
    its dispatcher died (reparented already, so ``os.getppid()`` would name the new parent) exits at once.
    """
    if _WATCH.get("pid") == os.getpid():
        return
    _WATCH["pid"] = os.getpid()
    parent = os.getppid() if parent is None else parent

    def watch():
        while True:
            if os.getppid() != parent:  # reparented: the dispatching process died
                os._exit(1)
            time.sleep(interval)

    threading.Thread(target=watch, name="doa-parent-watch", daemon=True).start()


def start_worker(parent: int) -> None:
    """Start a worker process (loky's initializer): watch ``parent``, import the estimator's modules."""
    import importlib

    watch_parent(parent)
    for name in WORKER_MODULES:
        importlib.import_module(name)


def local_backend():
    """Return joblib's local process pool, every worker started by :func:`start_worker`."""
    from joblib import parallel_config

    return parallel_config(backend="loky", initializer=start_worker, initargs=(os.getpid(),))


def _worker_pid() -> int:
    return os.getpid()


def cpu_count() -> int:
    """Return the CPUs this process may use (its affinity set where the platform tells)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def prestart(jobs: int) -> None:
    """Start ``jobs`` local workers in the background; each imports the estimator as it starts.

    Returns at once (a no-op for fewer than two workers or a second call in one process);
    :func:`wait_warm` joins the start-up before a search uses the pool.
    """
    if jobs < 2 or _WARM.get("thread") is not None:
        return

    def run():
        from joblib import Parallel, delayed

        try:
            with local_backend():
                _WARM["pids"] = Parallel(n_jobs=jobs)(delayed(_worker_pid)() for _ in range(jobs))
        except Exception as exc:  # noqa: BLE001  (a failed warm-up only loses the head start; the search reports)
            _WARM["error"] = repr(exc)

    thread = threading.Thread(target=run, name="doa-pool-start", daemon=True)
    _WARM["thread"] = thread
    thread.start()


def pool_started() -> bool:
    """Return whether :func:`prestart` has started this process's pool (it may still be starting)."""
    return _WARM.get("thread") is not None


def pool_starting() -> bool:
    """Return whether a :func:`prestart` is still under way (its workers importing)."""
    thread = _WARM.get("thread")
    return thread is not None and thread.is_alive()


def wait_warm() -> None:
    """Wait for a :func:`prestart` in progress to finish (the search then reuses its workers)."""
    thread = _WARM.get("thread")
    if thread is not None:
        thread.join()


def end_process(code: int | None) -> None:
    """Stop the local workers, flush the standard streams and end the process with status ``code``.

    The interpreter's teardown of numpy, scipy, pandas and matplotlib costs ~0.5 s and does nothing for a
    finished command: its files are closed and its workers are stopped here.  SIGINT and SIGTERM are ignored
    from the first line on: the status is decided, and a signal during the teardown changes nothing.  None
    is status 0; any other non-integer (a message) is raised again as ``SystemExit``, for Python to print
    with status 1.
    """
    import atexit
    import sys

    if code is not None and not isinstance(code, int):
        raise SystemExit(code)

    _ignore_signals()  # the status is decided: a signal now would only turn the teardown into a traceback
    shutdown()
    atexit._run_exitfuncs()  # joblib's and loky's clean-ups (temporary folders, the resource tracker)
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe or stream: nothing more can be written to it
            pass
    os._exit(code or 0)


def _ignore_signals() -> None:
    """Ignore SIGINT and SIGTERM from here on (main thread only; a no-op elsewhere).

    A signal that arrives once a command's exit status is decided (its output complete, or its one-line
    error printed) no longer changes it: before, Ctrl-C while the workers were stopped or an exit function
    ran printed a ``KeyboardInterrupt`` traceback (``Exception ignored in atexit callback``).
    """
    import signal

    if threading.current_thread() is threading.main_thread():
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, signal.SIG_IGN)


def shutdown() -> None:
    """Stop the local workers of this process's pool, if it has one."""
    import sys

    if "joblib" not in sys.modules:  # no pool was ever started
        return
    from joblib.externals.loky import reusable_executor

    ex = reusable_executor._executor
    if ex is not None:
        ex.shutdown(wait=True)
