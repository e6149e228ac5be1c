"""The foundations: lazy re-exports, the signal handling contexts and the one field reader."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import numpy as np
import pytest

from doa.core.errors import JobError, MarginError, PlantError
from doa.core.fields import MAX_NAME, FieldReader, check_keys
from doa.core.lazy import lazy_exports
from doa.core.signals import Interrupted, Stop, signal_number, signals_ignored, stop_on_signals


def test_lazy_exports_import_only_the_module_asked_for():
    """``from doa.sweep import plan`` imports doa.sweep.sweeps; importing the package imports none of them."""
    code = ("import sys, doa.sweep as s; before = 'doa.sweep.sweeps' in sys.modules; f = s.plan; "
            "print(before, 'doa.sweep.sweeps' in sys.modules, f.__module__, 'plan' in vars(s), "
            "'doa.sweep.figures' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["False", "True", "doa.sweep.sweeps", "True", "False"]


def test_lazy_exports_refuse_an_unknown_name():
    getattr_, dir_, names = lazy_exports("doa.core", {"JobError": "errors"})
    assert getattr_("JobError") is JobError and dir_() == names == ["JobError"]
    with pytest.raises(AttributeError, match="module 'doa.core' has no attribute 'nope'"):
        getattr_("nope")


def test_sigterm_becomes_stop_inside_the_block_and_is_restored_after():
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(Stop) as exc, stop_on_signals():
        os.kill(os.getpid(), signal.SIGTERM)
        signal.sigtimedwait([], 0)  # let the handler run
    assert exc.value.signum == signal.SIGTERM and signal_number(exc.value) == signal.SIGTERM
    assert signal.getsignal(signal.SIGTERM) == before
    assert signal_number(KeyboardInterrupt()) == signal.SIGINT


def test_signals_are_ignored_during_a_cleanup():
    before = signal.getsignal(signal.SIGINT)
    with signals_ignored():
        assert signal.getsignal(signal.SIGINT) == signal.getsignal(signal.SIGTERM) == signal.SIG_IGN
        os.kill(os.getpid(), signal.SIGINT)  # ignored: no KeyboardInterrupt
    assert signal.getsignal(signal.SIGINT) == before


def test_an_interrupted_estimate_exits_as_a_shell_reports_the_signal():
    exc = Interrupted(signal.SIGTERM, 3, 10)
    assert exc.exit_code == 128 + 15 and "3 of 10 rays stored" in str(exc)


def test_the_field_reader_names_source_field_value_and_expectation():
    rd = FieldReader("job.toml", JobError)
    table = {"tol": "small", "jobs": True, "name": "x"}
    with pytest.raises(JobError, match=r"^job.toml: field 'estimate.tol': got 'small', expected a number$"):
        rd.typed(table, "tol", "estimate.", (int, float), "a number")
    with pytest.raises(JobError, match="field 'estimate.jobs': got True, expected an integer"):
        rd.typed(table, "jobs", "estimate.", int, "an integer")  # a bool is no number
    assert rd.typed(table, "seed", "estimate.", int, "an integer", 7) == 7
    with pytest.raises(JobError, match="missing required field 'estimate.seed'"):
        rd.typed(table, "seed", "estimate.", int, "an integer")
    with pytest.raises(JobError, match=r"unknown field\(s\) \['jobs', 'tol'\] in \[x\]; valid: name$"):
        rd.known(table, {"name"}, "[x]")
    with pytest.raises(MarginError):  # the error class is the reader's
        FieldReader("m.toml", MarginError).known({"a": 1}, (), "[margin]")
    long = "y" * 500
    with pytest.raises(JobError) as exc:
        rd.typed({"k": [long]}, "k", "", str, "a string")
    assert len(str(exc.value)) < 300  # a long value is cut: the message stays one short line


def test_the_field_reader_checks_weights_against_their_definition():
    rd = FieldReader("plant 'p'")
    assert np.array_equal(rd.weight(2.0, "Q", 3), 2.0 * np.eye(3))
    assert np.array_equal(rd.weight([1.0, 4.0], "Q", 2), np.diag([1.0, 4.0]))
    W = [[2.0, 1.0], [1.0, 2.0]]  # eigenvalues 1 and 3: positive definite
    assert np.array_equal(rd.weight(W, "Q", 2), np.array(W))
    with pytest.raises(PlantError, match="expected a symmetric positive definite matrix"):
        rd.weight([[1.0, 2.0], [2.0, 1.0]], "Q", 2)  # eigenvalues -1 and 3
    with pytest.raises(PlantError, match="expected positive diagonal entries"):
        rd.weight([1.0, 0.0], "Q", 2)
    assert rd.string("a.b", "name") == "a.b"
    with pytest.raises(PlantError, match=f"at most {MAX_NAME}"):
        rd.names(["a" * (MAX_NAME + 1)], "names", 1)


def test_unknown_plant_keys_get_a_near_miss_hint():
    with pytest.raises(PlantError, match=r"unknown key 'limits.hii' \(did you mean 'hi'\?\); valid keys of "
                                         r"\[limits\]: lo, hi"):
        check_keys({"lo": 1, "hii": 2}, {"lo": "", "hi": ""}, "p.toml", "limits.", "[limits]")
