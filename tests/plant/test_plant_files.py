"""Strict plant files: unknown keys, near misses, sizes and names are one-line errors; the search path."""

from __future__ import annotations

import re

import numpy as np
import pytest
from typer.testing import CliRunner

from doa.cli.app import app
from doa.core.errors import PlantError
from doa.plant.files import available_plants, plant_entries, set_plants_dirs
from doa.plant.keys import MAX_DELAY, MAX_HORIZON
from doa.plant.model import load_plant, resolve_plant

from ..conftest import REPO

MIMO = (REPO / "plants" / "mimo2x5.toml").read_text()
runner = CliRunner()


def variant(tmp_path, old: str, new: str, name: str = "variant.toml"):
    assert old in MIMO, old
    p = tmp_path / name
    p.write_text(MIMO.replace(old, new, 1))
    return p


@pytest.mark.parametrize("old, new, fragment", [
    # misspelled keys at every level, with a near-miss hint and the valid keys of that table
    ('lo = [-0.5, -0.5, -0.5, -0.5, -0.5]', 'low = [-0.5, -0.5, -0.5, -0.5, -0.5]',
     "unknown key 'faults.tighter.low' (did you mean 'lo'?); valid keys of [faults.tighter]: description, "
     "lo, hi"),
    ('stuck = [{ actuator = 2', 'stuk = [{ actuator = 2',
     "unknown key 'faults.stuck.stuk' (did you mean 'stuck'?)"),
    ('[controller]', '[controler]',
     "unknown key 'controler' (did you mean 'controller'?); valid keys of the top level: name, description"),
    ('\nN = 10', '\nhorizon = 10',
     "unknown key 'controller.horizon'; valid keys of [controller]: N, Q, R_v, R_u, W_p"),
    ('kind = "transfer_matrix"', 'kind = "transfer_matrix"\npoles = 1',
     "unknown key 'model.poles' (did you mean 'pole'?); valid keys of [model] of kind transfer_matrix: "
     "kind, gain, pole, delay"),
    ('kind = "constant"', 'kind = "constant"\nBB = 1', "unknown key 'effectiveness.BB' (did you mean 'B'?)"),
    ('hi = [1.0, 1.0, 1.0, 1.0, 1.0]', 'hi = [1.0, 1.0, 1.0, 1.0, 1.0]\nrates = [1.0, 1.0, 1.0, 1.0, 1.0]',
     "unknown key 'limits.rates' (did you mean 'rate'?); valid keys of [limits]: lo, hi, lo_deg, hi_deg"),
    ('actuator = 2, position = 0.5', 'actuator = 2, pos = 0.5',
     "unknown key 'faults.stuck.stuck.pos' (did you mean 'position'?); valid keys of a stuck entry: "
     "actuator, position, position_deg"),
    ('kind = "transfer_matrix"', 'kind = "transfer_matrx"',
     "field 'model.kind': got 'transfer_matrx', expected one of transfer_matrix, discrete_state_space"),
    # range checks on fields that size allocations
    ('\nN = 10', f'\nN = {MAX_HORIZON + 1}',
     f"field 'controller.N': got {MAX_HORIZON + 1}, expected a horizon of at most"),
    ('delay = [[1, 3], [7, 1]]', f'delay = [[1, 3], [{MAX_DELAY + 1}, 1]]', f"integers in 0..{MAX_DELAY}"),
    ('output_names = ["y1", "y2"]', 'output_names = 5',
     "field 'output_names': got 5, expected a list of 2 names"),
    ('output_names = ["y1", "y2"]', 'output_names = ["y1", "y2", "y3"]', "got '3 names', expected 2 names"),
    ('output_names = ["y1", "y2"]', 'output_names = ["y1", "y1"]', "got 'y1', expected distinct names"),
    ('actuator_names = ["u1", "u2", "u3", "u4", "u5"]', 'actuator_names = ["u1", 2, "u3", "u4", "u5"]',
     "field 'actuator_names': got 2, expected a non-empty string"),
    ('name = "mimo2x5"', 'name = "../../etc/x"',
     "field 'name': got '../../etc/x', expected a name of at most 64"),
    ('[faults.tighter]', '[faults."a/b"]', "field 'faults': got 'a/b', expected a name"),
    ('sampling_time = 1.0', 'sampling_time = true',
     "field 'sampling_time': got True, expected a positive number"),
    ('\nQ = 1.0', '\nq = 1.0', "unknown key 'controller.q' (did you mean 'Q'?)"),
    ('lo = [-0.5, -0.5, -0.5, -0.5, -0.5]', 'lo = [-0.5, -0.5, -0.5, -0.5, -0.5]\nlo_deg = [1, 1, 1, 1, 1]',
     "fields 'faults.tighter.lo' and 'faults.tighter.lo_deg' both given"),
    ('stuck = [{ actuator = 2, position = 0.5 }]', 'stuck = [{ actuator = 2, position = 0.5 }, '
                                                   '{ actuator = 2, position = 0.1 }]',
     "got 2, expected each actuator stuck at most once"),
    ('stuck = [{ actuator = 2, position = 0.5 }]', 'stuck = { actuator = 2, position = 0.5 }',
     "field 'faults.stuck.stuck'"),
    ('\nQ = 1.0', '\nQ = [1.0, -2.0]',
     "field 'controller.Q': got [1.0, -2.0], expected positive diagonal entries"),
    # effectiveness faults
    ('effectiveness = [1.0, 0.3, 1.0, 1.0, 1.0]', 'effectiveness = [1.0, 1.3, 1.0, 1.0, 1.0]',
     "field 'faults.weak2.effectiveness': got [1.0, 1.3, 1.0, 1.0, 1.0], expected 5 gains in [0, 1]"),
    ('effectiveness = [1.0, 0.3, 1.0, 1.0, 1.0]', 'effectiveness = [1.0, 0.3, 1.0]',
     "field 'faults.weak2.effectiveness': got 'shape (3,)', expected shape (5,)"),
    ('effectiveness = [1.0, 0.3, 1.0, 1.0, 1.0]', 'effectiveness = [0.0, 0.0, 0.0, 0.0, 1.0]',
     "expected stuck or lost (k = 0) actuators leaving at least 2 independent healthy actuators "
     "(rank of the healthy effective columns is 1)"),
])
def test_bad_plant_file_is_one_line_error(tmp_path, old, new, fragment):
    p = variant(tmp_path, old, new)
    with pytest.raises(PlantError) as exc:
        load_plant(p)
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith(str(p)), msg
    assert fragment in msg, msg
    res = runner.invoke(app, ["plant", str(p)])  # the CLI: one line, exit code 2
    assert res.exit_code == 2 and res.output.strip() == f"doa: error: {msg}"


def test_misspelled_lo_no_longer_becomes_the_nominal_fault(tmp_path):
    """The issue's case: `low =` for `lo =` silently turned `tighter` into the nominal fault."""
    p = variant(tmp_path, 'lo = [-0.5, -0.5, -0.5, -0.5, -0.5]', 'low = [-0.5, -0.5, -0.5, -0.5, -0.5]')
    with pytest.raises(PlantError, match="did you mean 'lo'"):
        load_plant(p)


def test_error_never_echoes_a_long_value(tmp_path):
    p = variant(tmp_path, 'output_names = ["y1", "y2"]', f'output_names = "{"x" * 5000}"')
    with pytest.raises(PlantError) as exc:
        load_plant(p)
    assert len(str(exc.value)) < 400


def test_effectiveness_faults_are_read_into_the_condition():
    mimo = load_plant("mimo2x5")
    np.testing.assert_array_equal(mimo.fault("weak").gains, np.full(5, 0.5))
    np.testing.assert_array_equal(mimo.fault("weak2").gains, [1.0, 0.3, 1.0, 1.0, 1.0])
    assert mimo.fault("none").effectiveness is None and mimo.fault("stuck").nominal_effectiveness
    np.testing.assert_array_equal(mimo.fault("weak2").B_eff(mimo.B)[:, 1], 0.3 * mimo.B[:, 1])
    admire = load_plant("admire")
    np.testing.assert_array_equal(admire.fault("elevon_damage").gains, [1.0, 0.5, 1.0, 1.0])


def test_lost_actuator_leaving_rank_is_accepted_and_marked_lost(tmp_path):
    p = variant(tmp_path, 'effectiveness = [1.0, 0.3, 1.0, 1.0, 1.0]',
                'effectiveness = [1.0, 0.0, 1.0, 1.0, 1.0]')
    f = load_plant(p).fault("weak2")
    assert f.lost_mask.tolist() == [False, True, False, False, False]
    assert f.healthy.tolist() == [True, False, True, True, True]


def test_controller_weights_accept_diagonal_vectors(tmp_path):
    p = variant(tmp_path, "\nQ = 1.0", "\nQ = [2.0, 3.0]")
    np.testing.assert_array_equal(load_plant(p).defaults.Q, np.diag([2.0, 3.0]))


# ------------------------------------------------------------------------------------------ search path


def test_shipped_plants_come_from_the_package():
    names = available_plants()
    assert {"admire", "mimo2x5", "planar_robot", "thrusters3"} <= set(names)
    shipped = {e.name: e for e in plant_entries() if e.source == "package"}
    assert shipped["mimo2x5"].path.parent.name == "plants"


def test_user_folders_come_first_and_shadow(tmp_path, monkeypatch):
    env_dir, cli_dir = tmp_path / "env", tmp_path / "cli"
    env_dir.mkdir()
    cli_dir.mkdir()
    (env_dir / "mine.toml").write_text(MIMO.replace('name = "mimo2x5"', 'name = "mine"'))
    (cli_dir / "mimo2x5.toml").write_text(MIMO.replace("\nN = 10", "\nN = 7"))
    monkeypatch.setenv("DOA_PLANTS", str(env_dir))
    try:
        set_plants_dirs([cli_dir])
        assert load_plant("mine").name == "mine"
        assert load_plant("mimo2x5").defaults.N == 7  # the --plants-dir copy shadows the shipped one
        shadowed = [e for e in plant_entries() if e.shadowed]
        assert [(e.name, e.source) for e in shadowed] == [("mimo2x5", "package")]
        res = runner.invoke(app, ["--plants-dir", str(cli_dir), "plants"])
        assert res.exit_code == 0, res.output
        assert re.search(r"mine\s+DOA_PLANTS " + re.escape(str(env_dir)), res.output)
        assert "(shadowed by an earlier folder)" in res.output
    finally:
        set_plants_dirs([])
    assert load_plant("mimo2x5").defaults.N == 10


def test_plants_lists_an_invalid_user_file_as_an_error(tmp_path):
    (tmp_path / "broken.toml").write_text('name = "broken"\n')
    res = runner.invoke(app, ["--plants-dir", str(tmp_path), "plants"])
    assert res.exit_code == 2
    assert "mimo2x5" in res.output
    assert "doa: error: " in res.output and "missing required field 'sampling_time'" in res.output


def test_missing_plants_dir_is_one_line(tmp_path):
    res = runner.invoke(app, ["--plants-dir", str(tmp_path / "nope"), "plants"])
    assert res.exit_code == 2 and res.output.strip().startswith("doa: error: --plants-dir: got")


def test_plant_names_cannot_walk_out_of_the_search_path():
    with pytest.raises(Exception, match="unknown plant '../plants/mimo2x5'"):
        resolve_plant("../plants/mimo2x5")


def test_plant_command_shows_faults_and_json_carries_effectiveness():
    res = runner.invoke(app, ["plant", "mimo2x5"])
    assert res.exit_code == 0
    assert "weak2" in res.output and "effectiveness 1, 0.3, 1, 1, 1" in res.output
    assert "1 outside the unit circle" in res.output
    res = runner.invoke(app, ["plant", "mimo2x5", "--json"])
    import json

    data = json.loads(res.output)
    assert data["faults"]["weak"]["effectiveness"] == [0.5] * 5
    assert data["faults"]["stuck"]["stuck"] == [{"actuator": 2, "position": 0.5}]


def test_a_table_field_given_a_value_is_one_line():
    from doa.plant.reader import read_plant

    with pytest.raises(PlantError, match="^src: field 'model': got 3, expected a table$"):
        read_plant({"name": "x", "sampling_time": 1.0, "model": 3}, "src")
