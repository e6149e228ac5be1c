"""Shared fixtures: plants by name and small plant files written to a temporary folder."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

# Let the run's processes share compiled modules.  PYTHONDONTWRITEBYTECODE, set on the development machine,
# would make every xdist worker rewrite the asserts of all 91 test modules itself (about 8 s of CPU per
# worker on a fresh clone) and every subprocess recompile doa.  Set before any test module is imported.
sys.dont_write_bytecode = False

from doa.plant.model import load_plant  # noqa: E402

REPO = Path(__file__).resolve().parent.parent


def pytest_sessionstart(session):
    """Split the assertion rewriting of the test modules between the xdist workers.

    Every worker collects every test module, in the same order, and rewrites its asserts unless a cached
    rewrite (``__pycache__/*-pytest-*.pyc``, written atomically by pytest) is there already.  Worker 0
    collects from the first module; worker k > 0 first rewrites and caches the modules backwards from the
    (n - k + 1)/n mark of the list, stopping at the first one already cached, so each module is rewritten
    about once per run instead of once per worker.  Nothing is imported or executed here: pytest's own
    rewrite and cache functions only.  Outside xdist, or if pytest's internals differ, nothing happens.
    """
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    count = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    if not worker.startswith("gw") or worker == "gw0" or count < 2:
        return
    try:
        from _pytest.assertion.rewrite import (
            PYC_TAIL,
            _rewrite_test,
            _write_pyc,
            assertstate_key,
            get_cache_dir,
        )

        state = session.config.stash[assertstate_key]
    except (ImportError, KeyError):
        return
    files = sorted(Path(__file__).resolve().parent.rglob("test_*.py"))
    k = int(worker[2:])
    start = len(files) * (count - k + 1) // count - 1
    for fn in reversed(files[: max(start + 1, 0)]):
        cache_dir = get_cache_dir(fn)
        pyc = cache_dir / (fn.name[:-3] + PYC_TAIL)
        if pyc.exists():
            return  # the worker before this one is there: the rest are cached or being cached
        cache_dir.mkdir(exist_ok=True)
        try:
            source_hash, co = _rewrite_test(fn, session.config)
        except SyntaxError:
            return  # collection reports it
        _write_pyc(state, co, source_hash, pyc)


@pytest.fixture(scope="session")
def mimo():
    """The mimo2x5 plant of Example 3."""
    return load_plant("mimo2x5")


SCALAR_PLANT = """
name = "scalar"
description = "x+ = {lam} x + v, v = u1 + u2 + u3: one anti-stable mode, three actuators"
sampling_time = 1.0
output_names = ["y"]
[model]
kind = "discrete_state_space"
A = [[{lam}]]
Bv = [[1.0]]
C = [[1.0]]
[effectiveness]
B = [[1.0, 1.0, 1.0]]
[limits]
lo = [-1.0, -1.0, -1.0]
hi = [1.0, 1.0, 1.0]
[faults.none]
[faults.stuck]
stuck = [{{ actuator = 3, position = 0.5 }}]
[controller]
N = {N}
Q = {Q}
R_v = 1.0
R_u = 1.0
"""


@pytest.fixture
def scalar_plant_file(tmp_path):
    """Write the scalar anti-stable plant (λ, horizon and output weight chosen by the test)."""

    def make(lam=1.5, N=5, Q=1000.0):
        p = tmp_path / "scalar.toml"
        p.write_text(SCALAR_PLANT.format(lam=lam, N=N, Q=Q))
        return p

    return make


# Example 1 (jobs/example1-admire.toml) compressed from 75 s to 3 s: its events and segments moved to match
EXAMPLE1_IN_3S = [
    ("t_s = 25.0", "t_s = 1.0"),
    ("t_s = 30.0", "t_s = 1.5"),
    ("t_s = 50.0", "t_s = 2.0"),
    ("t_s = 60.0", "t_s = 2.5"),
    ("from_s = 25.0", "from_s = 1.0"),
    ("to_s = 25.0", "to_s = 1.0"),
    ("from_s = 50.0", "from_s = 2.0"),
    ("to_s = 50.0", "to_s = 2.0"),
    ("to_s = 75.0", "to_s = 3.0"),
]
