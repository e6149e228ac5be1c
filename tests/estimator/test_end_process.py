"""The end of a finished command (doa.estimator.pool.end_process): a signal then changes nothing.

Before: Ctrl-C while the workers were being stopped or an exit function ran printed a KeyboardInterrupt
traceback (``Exception ignored in atexit callback``) after the command's own output.
"""

from __future__ import annotations

import signal
import subprocess
import sys

import pytest

_LATE_SIGNAL = """
import atexit, os, signal, sys, time
from doa.estimator.pool import end_process
def late():  # a signal arrives while the finished command tears down (an exit function runs)
    os.kill(os.getpid(), {signum})
    time.sleep(0.2)
atexit.register(late)
print("done", flush=True)
end_process({code})
"""


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
@pytest.mark.parametrize("code", [0, 2])
def test_a_signal_during_the_teardown_keeps_the_status_and_prints_nothing(signum, code):
    res = subprocess.run([sys.executable, "-c", _LATE_SIGNAL.format(signum=int(signum), code=code)],
                         capture_output=True, text=True, timeout=60)
    assert (res.returncode, res.stdout, res.stderr) == (code, "done\n", "")


def test_end_process_ignores_signals_only_in_the_main_thread(monkeypatch):
    import threading

    from doa.estimator import pool

    seen = []
    monkeypatch.setattr(signal, "signal", lambda s, h: seen.append(s))
    worker = threading.Thread(target=pool._ignore_signals)
    worker.start()
    worker.join()
    assert seen == []
    pool._ignore_signals()
    assert seen == [signal.SIGINT, signal.SIGTERM]
