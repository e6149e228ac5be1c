"""Text the CLI shows (doa.cli.text), built from known plants, faults, events and job outcomes."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import pandas as pd

from doa.cli.text import (
    event_line,
    fault_line,
    jobs_listing,
    outcome_lines,
    plant_description,
    plants_listing,
)
from doa.core.jobfiles import shipped_jobs
from doa.plant.model import load_plant


def test_fault_lines_name_stuck_actuators_and_gains():
    mimo = load_plant("mimo2x5")
    assert fault_line(mimo.fault("none")) == mimo.fault("none").description
    stuck = fault_line(mimo.fault("stuck"))
    assert stuck == f"{mimo.fault('stuck').description}  [stuck 2 at 0.5]"  # 1-based, as in the plant file
    assert fault_line(mimo.fault("weak2")).endswith("  [effectiveness 1, 0.3, 1, 1, 1]")


def test_plant_description_of_a_double_integrator():
    p = load_plant("thrusters3")
    lines = plant_description(p)
    assert lines[0] == f"thrusters3: {p.description}"
    assert lines[2] == "  n=4 states, d=2 virtual controls, m=3 actuators, k=2 outputs, Ts=0.1 s"
    assert lines[3] == "  states: x, y, xdot, ydot" and lines[4] == "  outputs: x, y"
    assert lines[5] == "  actuators: thruster_x [-1, 1], thruster_y [-1, 1], thruster_diag [-1, 1]"
    # all four eigenvalues of a discretised double integrator are 1: on the unit circle, none outside
    assert lines[6] == "  eigenvalues of A: max |λ| = 1, 0 outside the unit circle, 4 on it"
    assert lines[7] == "  controller: N=20" and lines[8] == "  faults:"
    assert lines[9:-1] == [f"    {name:<5}  {fault_line(f)}" for name, f in p.faults.items()]
    assert lines[-1] == "  (--json for the matrices)"


def test_event_lines_of_known_events():
    run = {"index": 0, "total": 6, "controller": "fca", "point": {"N": 4}, "rows": 8, "computed": 3,
           "wall_s": 1.25, "infeasible": []}
    assert event_line("run", run) == 'run 1/6 fca      {"N": 4}: 8 rows, 3 searched, 1.2 s'
    assert event_line("run", {**run, "infeasible": ["standard", "fca"]}).endswith(
        ", infeasible: standard, fca")
    method = {"index": 2, "total": 3, "key": "fca/none", "samples": 750, "final_status": "solved",
              "wall_s": 0.04}
    assert event_line("method", method) == "method 3/3 fca/none: 750 samples, solved, 0.0 s"
    assert event_line("margin", {"done": 2, "total": 5, "label": "prop_stbd"}) == "margins 2/5 prop_stbd"
    assert event_line("ray", {}) is None


def _table():
    return pd.DataFrame({"N": [2, 4], "area": [1.5, 2.25]})


def test_outcome_lines_of_each_job_kind():
    rows = pd.DataFrame({"r": [1.0, 2.0, 3.0]})
    rows.attrs.update(path="results/s.parquet", computed=2)
    sweep = SimpleNamespace(summary=_table(), rows=rows, wall_s=3.14159,
                            figures=[Path("f/s-vs-N.png"), Path("f/s-vs-N.svg")])
    lines = outcome_lines("sweep", sweep, quiet=False)
    assert lines[0].splitlines()[0].replace(" ", "") == "|N|area|"
    assert lines[1:] == ["wrote results/s.parquet (3 rows, 2 rays searched, 3.1 s)", "wrote f/s-vs-N.png"]
    assert outcome_lines("sweep", sweep, quiet=True) == lines[1:]
    scen = SimpleNamespace(tables={"2": pd.DataFrame({"key": ["a"], "J": [0.5]})}, figures=[Path("fig.png")],
                           path=Path("sc.parquet"), records=[1, 2])
    lines = outcome_lines("scenario", scen, quiet=False)
    assert lines[0] == "Table 2" and "key" not in lines[1] and "J" in lines[1]
    assert lines[2:] == ["wrote fig.png", "wrote sc.parquet (2 rows)"]
    margin = SimpleNamespace(tables={"dpship": _table()}, figures=[], path=Path("m.parquet"), rows=[0] * 4,
                             wall_s=12.0)
    assert outcome_lines("margin", margin, quiet=True) == ["wrote m.parquet (4 rows, 12.0 s)"]
    assert outcome_lines("margin", margin, quiet=False)[0] == "dpship:"
    assert outcome_lines("unknown", margin, quiet=False) == []


def test_plants_listing_lists_the_shipped_plants():
    lines, bad = plants_listing()
    assert lines[0].split() == ["name", "source", "n", "d", "m", "faults", "description"]
    row = next(ln for ln in lines if ln.startswith("thrusters3 "))
    p = load_plant("thrusters3")
    assert row.split()[:5] == ["thrusters3", "package", "4", "2", "3"]
    assert row.endswith("  " + p.description) and "none, stuck, weak" in row
    widths = {len(ln) - len(ln.lstrip()) for ln in lines}
    assert widths == {0} and bad == []


def test_jobs_listing_names_every_shipped_job():
    lines = jobs_listing()
    jobs = shipped_jobs()
    assert len(lines) == len(jobs) + 1
    assert [ln.split()[0] for ln in lines[:-1]] == [p.stem for p in jobs]
    assert lines[-1].startswith(f"({len(jobs)} jobs in ")
    assert lines[-1].endswith("; run one with: doa run NAME)")
    smoke = next(ln for ln in lines if ln.split()[0] == "smoke")
    assert smoke.split()[1] == "estimate"
