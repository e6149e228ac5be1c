"""One-line errors and exit codes of the command line (doa.cli.errors) on known errors."""

from __future__ import annotations

import errno

import pytest
import typer

from doa.cli.errors import _state, error_line, handles_errors
from doa.core.errors import DoaError, PlantError
from doa.core.signals import Interrupted, Stop


@pytest.mark.parametrize("exc,line", [
    (PlantError("p.toml: A:\n  got 3 rows,   expected 4"), "p.toml: A: got 3 rows, expected 4"),
    (MemoryError(),
     "out of memory (a limit such as ulimit -v, or the machine's memory); free memory or lower "
                    "the work"),
    (RecursionError("maximum recursion depth exceeded"),
     "input nested too deeply to read (a plant or job file with arrays or tables nested hundreds deep)"),
    (ImportError("libopenblas.so: cannot allocate memory\nsecond line"),
     "a library failed to load (libopenblas.so: cannot allocate memory); under a memory limit (ulimit -v) "
     "raise it"),
    (ImportError(""), "a library failed to load (ImportError); under a memory limit (ulimit -v) raise it"),
    (FileNotFoundError(errno.ENOENT, "No such file or directory", "jobs/x.toml"),
     "jobs/x.toml: No such file or directory"),
    (OSError("disk on fire"), "disk on fire"),
])
def test_error_line_of_known_errors(exc, line):
    assert error_line(exc) == line
    assert "\n" not in error_line(exc)


def test_an_import_error_line_is_cut_at_160_characters():
    line = error_line(ImportError("x" * 500))
    assert line == f"a library failed to load ({'x' * 160}); under a memory limit (ulimit -v) raise it"


def _raising(exc):
    @handles_errors
    def command():
        raise exc

    return command


@pytest.mark.parametrize("exc,code,text", [
    (DoaError("bad value\nfor tol"), 2, "doa: error: bad value for tol\n"),
    (MemoryError(), 2, "doa: error: out of memory"),
    (KeyboardInterrupt(), 130, "doa: interrupted\n"),
    (Stop(15), 143, "doa: interrupted (signal 15); nothing was written\n"),
    (Interrupted(2, 3, 10), 130, "doa: interrupted: 3 of 10 rays stored; rerun the same command to finish\n"),
])
def test_handles_errors_prints_one_line_and_exits_with_its_code(capsys, exc, code, text):
    with pytest.raises(typer.Exit) as info:
        _raising(exc)()
    assert info.value.exit_code == code
    err = capsys.readouterr().err
    assert err.startswith(text) and err.count("\n") == 1


def test_debug_shows_the_error_itself_and_other_errors_pass(monkeypatch):
    monkeypatch.setitem(_state, "debug", True)
    with pytest.raises(DoaError, match="bad"):
        _raising(DoaError("bad"))()
    monkeypatch.setitem(_state, "debug", False)
    with pytest.raises(ZeroDivisionError):  # a bug is not an input error: its traceback is kept
        _raising(ZeroDivisionError())()

    @handles_errors
    def fine(a, b=2):
        """Add."""
        return a + b

    assert fine(1, b=3) == 4 and fine.__name__ == "fine" and fine.__doc__ == "Add."
