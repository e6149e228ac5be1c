"""docs/plant-format.md cannot drift from the reader: every table of keys matches, and its example loads."""

from __future__ import annotations

import re

import numpy as np

from doa.plant.model import load_plant
from doa.plant.reader import EFFECTIVENESS_KINDS, MODEL_KINDS, key_tables

from ..conftest import REPO

DOC = (REPO / "docs" / "plant-format.md").read_text()


def doc_key_tables() -> dict[str, dict[str, str]]:
    """``{heading: {key: meaning}}`` for every heading followed by a ``| key | meaning |`` table."""
    tables: dict[str, dict[str, str]] = {}
    heading = None
    for line in DOC.splitlines():
        m = re.match(r"#{2,3} (.+)", line)
        if m:
            heading = m.group(1).strip()
            continue
        row = re.match(r"\| `([^`]+)` \| (.*) \|$", line)
        if row and heading is not None and heading not in ("[model]", "[effectiveness]"):
            tables.setdefault(heading, {})[row.group(1)] = row.group(2)
    return tables


def test_every_key_table_of_the_reader_is_documented_exactly():
    assert doc_key_tables() == key_tables()


def test_every_model_and_effectiveness_kind_is_listed_with_its_summary():
    for registry in (MODEL_KINDS, EFFECTIVENESS_KINDS):
        for kind in registry.values():
            assert f"| `{kind.name}` | {kind.summary} |" in DOC


def test_documented_example_loads(tmp_path):
    block = re.search(r"```toml\n(.*?)```", DOC, re.S).group(1)
    p = tmp_path / "pendulum3.toml"
    p.write_text(block)
    plant = load_plant(p)
    assert (plant.n, plant.d, plant.m, plant.k) == (4, 1, 3, 2)
    assert list(plant.faults) == ["none", "left_stuck", "right_weak"]
    lam = np.abs(np.linalg.eigvals(plant.A))
    np.testing.assert_allclose(lam.max(), np.exp(np.sqrt(21.56) * 0.05), rtol=1e-9)


def test_readme_worked_example_is_the_shipped_file_and_its_output(monkeypatch):
    import tomllib

    from typer.testing import CliRunner

    from doa.cli.app import app

    readme = (REPO / "README.md").read_text()
    section = readme[readme.index("## Adding a plant"):readme.index("## Adding a controller")]
    block = re.search(r"```toml\n(.*?)```", section, re.S).group(1)
    assert tomllib.loads(block) == tomllib.loads((REPO / "plants" / "thrusters3.toml").read_text())
    shown = re.search(r"\$ doa plant plants/thrusters3.toml\n(.*?)\n\$ ", section, re.S).group(1)
    monkeypatch.chdir(REPO)
    res = CliRunner().invoke(app, ["plant", "plants/thrusters3.toml"])
    assert res.exit_code == 0 and res.output.rstrip("\n") == shown
