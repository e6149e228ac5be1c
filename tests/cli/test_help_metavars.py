"""``--help`` shows click's type names (TEXT, INTEGER, PATH; none for flags) for every command.

doa.cli.errors._readable_metavars replaces a method of typer's parameter class (typer has no public hook
for the type label): these tests fail loudly when a typer release renames it, instead of the help quietly
going back to ``<bool>`` and ``<list[str]>``.
"""

from __future__ import annotations

import re

import pytest
import typer
from typer.testing import CliRunner

from doa.cli.app import app

_TYPER_LABEL = re.compile(r"<[A-Za-z_][\w\[\], |.]*>")  # typer's own labels: <bool>, <int>, <list[str]>


def test_the_help_hook_is_installed_on_typers_parameter_class():
    base = getattr(typer.core, "_TyperParameter", None)
    assert base is not None and hasattr(base, "display_type"), (
        f"typer {typer.__version__} has no _TyperParameter.display_type: update "
        "doa.cli.errors._readable_metavars")
    assert getattr(base, "_doa_readable", False), "doa.cli.errors._readable_metavars did not apply"


def _commands():
    return sorted(c.name or c.callback.__name__ for c in app.registered_commands)


@pytest.mark.parametrize("command", _commands())
def test_every_commands_help_has_readable_metavars(command):
    res = CliRunner().invoke(app, [command, "--help"], env={"COLUMNS": "160"})
    assert res.exit_code == 0, res.output
    assert not _TYPER_LABEL.findall(res.output), (command, _TYPER_LABEL.findall(res.output))
