"""click's usage errors (bad option values, unknown options, missing arguments) are one line and exit 2.

In standalone mode click prints a usage box of five lines or more; ``doa.cli.errors.run`` turns its message
into the ``doa: error: ...`` line every other bad input gets.
"""

import subprocess
import sys

import pytest

from doa.cli.errors import run


@pytest.mark.parametrize("args,words", [
    (["simulate", "--plant", "mimo2x5", "--steps", "-1"],
     ["doa simulate", "'--steps'", "greater than or equal to 1"]),
    (["estimate", "--bogus"], ["doa estimate", "No such option: --bogus"]),
])
def test_a_usage_error_is_one_line_and_exit_2(args, words):
    proc = subprocess.run([sys.executable, "-m", "doa", *args], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("doa: error: ")
    for w in words:
        assert w in lines[0]
    assert proc.stdout == ""


def test_run_returns_the_commands_status_and_maps_usage_errors(monkeypatch, capsys):
    """In-process: a command's own exit status passes through, a missing argument becomes status 2."""
    from doa.cli.app import app

    monkeypatch.setattr(sys, "argv", ["doa", "plants"])
    assert run(app) == 0
    capsys.readouterr()
    monkeypatch.setattr(sys, "argv", ["doa", "run"])
    assert run(app) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["doa: error: doa run: Missing argument 'job'. (see doa run --help)"]
    monkeypatch.setattr(sys, "argv", ["doa", "estimate", "--plant", "nosuch"])
    assert run(app) == 2  # a DoaError inside the command: its own one line, typer.Exit(2) passed through
    assert capsys.readouterr().err.strip().startswith("doa: error: unknown plant 'nosuch'")


def test_another_click_error_is_one_line_and_status_2(monkeypatch, capsys):
    """click's errors that are not usage errors (a file it cannot open) are bad input too: one line, 2."""
    import importlib

    import typer

    from doa.cli.errors import _click_errors

    exceptions = importlib.import_module(_click_errors()[0].__module__)  # the click typer itself uses
    tiny = typer.Typer()

    @tiny.command()
    def go():
        raise exceptions.FileError("data.csv", hint="no such file")

    @tiny.command()
    def other():
        pass

    monkeypatch.setattr(sys, "argv", ["doa", "go"])
    assert run(tiny) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("doa: error: ") and "data.csv" in err[0], err
