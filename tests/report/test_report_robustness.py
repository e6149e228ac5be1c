"""The report's robustness section against the decoupled plant, whose robust domains are closed forms.

A small sweep of the same shape as ``jobs/robustness-*.toml`` (disturbance scale 0 and 0.5, ``mismatch_A``
1.03, ``mismatch_B`` 0.9) on ``tests/plants/decoupled.toml``: every ray's true radius is known
(``(s_B g - s_w w) / (s_A a - 1)`` per axis side), so the section's intervals must hold the mean true radius
over the same rays, and its relative sizes the mean ratio of true radii.
"""

from __future__ import annotations

import numpy as np
import pytest

from doa.core.jobfiles import find_job, read_job
from doa.report.robustness import ROBUSTNESS_JOBS, least_loss, robustness_section, robustness_table
from doa.sweep.sweeps import run_sweep, sweep_from_table

from ..conftest import REPO
from ..loop.test_robust import RANGES, truth

PLANT = str(REPO / "tests" / "plants" / "decoupled.toml")
A = np.array([1.05, 1.1])
GUST = np.array([0.2, 0.1])
POINTS = [{"disturbance_scale": 0.0, "mismatch_A": 1.0, "mismatch_B": 1.0},
          {"disturbance_scale": 0.5, "mismatch_A": 1.0, "mismatch_B": 1.0},
          {"disturbance_scale": 0.0, "mismatch_A": 1.03, "mismatch_B": 1.0},
          {"disturbance_scale": 0.0, "mismatch_A": 1.0, "mismatch_B": 0.9}]


def true_radius(d, p):
    ranges = [(p["mismatch_B"] * lo, p["mismatch_B"] * hi) for lo, hi in RANGES["stuck"]]
    return truth(d, p["mismatch_A"] * A, ranges, p["disturbance_scale"] * GUST)


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("robust")
    table = {"plant": PLANT, "faults": ["stuck"], "controllers": ["fca", "standard"], "rays": "sphere:16",
             "tol": 1e-3, "jobs": 1, "disturbances": ["gust"], "disturbance_scale": 0.0,
             "out": str(tmp / "robustness-decoupled.parquet"), "points": POINTS}
    return run_sweep(sweep_from_table(table, tmp / "job.toml")[0])


def test_intervals_hold_the_true_mean_radius_and_relative_size(sweep):
    t = robustness_table(sweep)
    assert len(t) == 2 * len(POINTS) and set(t.rays) == {16}
    for _, row in t.iterrows():
        p = {k: row[k] for k in ("disturbance_scale", "mismatch_A", "mismatch_B")}
        rows = sweep[(sweep.controller == row.controller)
                     & np.all([sweep[k] == v for k, v in p.items()], axis=0)].sort_values("ray")
        D = rows[["d_0", "d_1"]].to_numpy()
        r_true = np.array([true_radius(d, p) for d in D])
        r_nom = np.array([true_radius(d, POINTS[0]) for d in D])
        assert row.mean_r_lo <= r_true.mean() <= row.mean_r_hi, (row.setting, row.controller)
        assert row.mean_r == pytest.approx(r_true.mean(), rel=2e-3)  # r_lo within the bracket of the truth
        rel = float(np.mean(r_true / r_nom))
        if row.setting != "nominal":
            assert row.relative_lo <= rel <= row.relative_hi, (row.setting, row.controller)
            assert row.relative == pytest.approx(rel, rel=3e-3)
        simulated = p["disturbance_scale"] > 0
        assert (row.simulated, row.certified) == ((16, 0) if simulated else (0, 16)), row.setting


def test_least_loss_names_equal_designs_not_distinguishable(sweep):
    """On the decoupled plant both designs reach the robust NCR: equal domains, no winner claimed."""
    loss = least_loss(robustness_table(sweep))
    assert list(loss.setting) == ["disturbance × 0.5", "A_true = 1.03 A", "B_true = 0.9 B"]
    assert loss.verdict.str.startswith("not distinguishable from").all()
    assert (loss["FCA vs standard"] == "not distinguishable").all()


def test_section_text_says_what_is_certified(sweep):
    paths = {"robustness-mimo2x5": sweep.attrs["path"]}
    text = "\n".join(robustness_section(paths))
    assert "### mimo2x5" in text and "Which design loses least" in text
    assert "ok_simulated" in text and "16 sim." in text and "16 cert." in text
    assert "robustness results not found" in "\n".join(robustness_section({}))


@pytest.mark.parametrize("key", list(ROBUSTNESS_JOBS))
def test_robustness_jobs_are_valid_sweeps(key):
    """The report's jobs parse: four designs, fault stuck, the nominal point first, the knobs as points."""
    sweep, _ = sweep_from_table(*read_job(find_job(ROBUSTNESS_JOBS[key]))[1:])
    assert set(sweep.base.controllers) == {"fca", "standard", "fca-terminal", "standard-terminal"}
    assert sweep.base.faults == ("stuck",) and sweep.base.disturbances
    assert sweep.points[0] == {"disturbance_scale": 0.0, "mismatch_A": 1.0, "mismatch_B": 1.0}
    assert {k for p in sweep.points for k in p} == {"disturbance_scale", "mismatch_A", "mismatch_B"}
