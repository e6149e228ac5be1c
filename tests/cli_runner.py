"""Run the typer app in-process from another working folder (CliRunner has no ``cwd``)."""

import os

from typer.testing import CliRunner

from doa.cli.app import app


def cli_in(args, cwd):
    """Invoke ``doa ARGS`` in-process with ``cwd`` as the working folder; return CliRunner's result."""
    old = os.getcwd()
    os.chdir(cwd)
    try:
        return CliRunner().invoke(app, args)
    finally:
        os.chdir(old)
