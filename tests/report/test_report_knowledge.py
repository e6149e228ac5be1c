"""The knowledge section's sentences follow from the numbers: synthetic sweeps whose answer is known."""

import json

import numpy as np
import pytest

from doa.estimator.batch import BELIEF_COLUMNS
from doa.report.knowledge import knowledge_section, relative_size
from doa.results.schema import schema, to_table, write_atomic
from doa.sweep.sweeps import column_types, read_sweep


def write_sweep(path, param, values, radius, rays="grid:8", n=2, extra=None):
    """Write a results file of a sweep over ``param``; ray ``i`` has radius ``radius(ctl, value, i, belief)``.

    Grid rays: the unit circle of a plant with ``C = I`` (two states, two outputs); sphere rays: ``K``
    fixed unit directions in ``R^n``.  ``extra`` adds constant columns (e.g. ``believed``) per row.
    """
    K = int(rays.split(":")[1])
    rng = np.random.default_rng(1)
    if rays.startswith("grid"):
        theta = 2 * np.pi * np.arange(K) / K
        D = np.column_stack([np.cos(theta), np.sin(theta)])
    else:
        theta = np.full(K, np.nan)
        D = rng.standard_normal((K, n))
        D /= np.linalg.norm(D, axis=1, keepdims=True)
    k = D.shape[1] if rays.startswith("grid") else 2
    rows = []
    for value in values:
        for ctl in ("fca", "standard"):
            for fault, belief in (extra or {}).get("believed", [("f", None)]):
                for i in range(K):
                    r = radius(ctl, value, i, belief)
                    status = "ok_simulated" if param == "max_iter" and value != "exact" else "ok"
                    row = {"plant": "synth", "fault": fault, "controller": ctl, "ray": i, "theta": theta[i],
                           "r_lo": r, "r_hi": r * 1.0005, "r_ncr": 2 * r, "status": status, "n_sims": 1,
                           "n_steps": 1, "n_bisect": 1, "wall_s": 0.0, "r_undecided": np.nan,
                           "r_bounded": np.nan,
                           "decided_by": ("simulated" if status == "ok_simulated" else "terminal_set")
                           + "/ncr_exit",
                           "believed": belief or fault, "detection_delay": 0,
                           param: value}
                    row.update({f"d_{j}": D[i, j] for j in range(D.shape[1])})
                    row.update({f"x_{j}": r * D[i, j] for j in range(D.shape[1])})
                    row.update({f"y_{j}": r * D[i, j] for j in range(k)})
                    row.update({f"yncr_{j}": 2 * r * D[i, j] for j in range(k)})
                    rows.append(row)
    import pandas as pd

    df = pd.DataFrame(rows)
    names = [param, *(["believed"] if extra else [])]
    sch = schema(D.shape[1], k, {**BELIEF_COLUMNS, **{c: column_types()[c] for c in names}})
    meta = {"config": json.dumps({"rays": rays, "outputs": [0, 1], "tol": 1e-3}), "sweep_params":
            json.dumps(names), "infeasible": "[]", "version": "test"}
    write_atomic(to_table(df, sch, meta), path)
    return path


def section(tmp_path, key, path, sweep_figures=False):
    """Return the knowledge section built from one results file, as one string.

    The sweep's own figures (:func:`doa.sweep.figures.write_sweep_figures`, most of the time of a section)
    are drawn only where a test checks them (``sweep_figures``); the relative-size figure always is.
    """
    from unittest import mock

    def build():
        return "\n".join(knowledge_section({key: path}, tmp_path / "fig", lambda p: p.name))

    if sweep_figures:
        return build()
    with mock.patch("doa.report.knowledge._figures", lambda df, figdir, rel: [""]):
        return build()


DELAYS = [0, 1, 5, 20]


@pytest.mark.parametrize("shrinks, word", [("fca", "less gracefully than"),
                                           ("standard", "more gracefully than"), (None, "as gracefully as")])
def test_delay_verdict_both_ways_from_grid_areas(tmp_path, shrinks, word):
    """Radii scaled by s(K) = 1 - 0.02 K: the projected area scales by s(K)^2, exactly."""
    def radius(ctl, K, i, _):
        return (2.0 + np.cos(i)) * (1 - 0.02 * K if ctl == shrinks else 1.0)

    path = write_sweep(tmp_path / "delay-sweep.parquet", "detection_delay", DELAYS, radius)
    text = section(tmp_path, "delay-sweep", path, sweep_figures=shrinks == "fca")
    if shrinks == "fca":  # the sweep's figures follow the section, named after the results file
        assert "![delay-sweep-vs-detection_delay](delay-sweep-vs-detection_delay.png)" in text
        assert (tmp_path / "fig" / "delay-sweep-vs-detection_delay.png").is_file()
    assert f"FCA-MPC's domain degrades {word} standard MPC's" in text
    f, s = (0.6 ** 2, 1.0) if shrinks == "fca" else (1.0, 0.6 ** 2) if shrinks == "standard" else (1.0, 1.0)
    assert (f"at K = 20 samples FCA-MPC's domain is {f:.3g} times its size at K = 0 and standard MPC's "
            f"{s:.3g} times") in text
    assert (tmp_path / "fig" / "delay-sweep-relative.png").is_file()
    assert "![delay-sweep relative size](delay-sweep-relative.png)" in text


def test_sphere_relative_size_is_the_volume_scale_with_a_collapsed_interval(tmp_path):
    """Scaling every ray of R^3 by s gives a geometric-mean volume ratio s^3 with the interval [s^3, s^3]."""
    def radius(ctl, K, i, _):
        return (1.0 + 0.1 * i) * (0.5 if ctl == "fca" and K > 0 else 1.0)

    path = write_sweep(tmp_path / "d.parquet", "detection_delay", [0, 2], radius, rays="sphere:16", n=3)
    rel = relative_size(read_sweep(path), "detection_delay", 0)
    fca = rel[(rel.controller == "fca") & (rel.detection_delay == 2)].iloc[0]
    np.testing.assert_allclose([fca.rel, fca.rel_lo, fca.rel_hi, fca.vol], 0.125, rtol=1e-12)
    std = rel[(rel.controller == "standard") & (rel.detection_delay == 2)].iloc[0]
    np.testing.assert_allclose([std.rel, std.vol], 1.0, rtol=1e-12)
    text = section(tmp_path, "delay-sweep-admire", path)
    assert "degrades less gracefully than standard MPC's" in text
    assert "FCA-MPC's domain is 0.125 times" in text


@pytest.mark.parametrize("wins_at", [3, None])
def test_budget_verdict_both_ways(tmp_path, wins_at):
    """FCA-MPC's radii are 1.2 x standard MPC's at budget 3 (area ratio 1.44) and 0.8 x elsewhere (0.64)."""
    def radius(ctl, b, i, _):
        r = 1.0 + 0.5 * np.sin(i)
        return r * (1.2 if b == str(wins_at) else 0.8) if ctl == "fca" else r

    path = write_sweep(tmp_path / "budget-sweep.parquet", "max_iter", ["2", "3", "exact"], radius)
    text = section(tmp_path, "budget-sweep", path)
    if wins_at:
        assert "FCA-MPC's domain is larger than standard MPC's at max_iter = 3 (FCA / standard 1.44)" in text
        assert "the larger on at most 100 % of the rays (max_iter = 3)" in text
    else:
        assert ("at no budget measured (2, 3, exact) is FCA-MPC's domain larger than standard MPC's: the "
                "FCA / standard ratio stays between 0.64 and 0.64") in text
        assert "the larger on none of the 8 rays at any budget" in text


def test_effectiveness_verdicts_with_and_without_knowledge(tmp_path):
    """Known loss: FCA-MPC shrinks with k, standard MPC not; unknown: standard MPC loses 10 % more radius."""
    def radius(ctl, k, i, belief):
        r = (1.0 + 0.2 * np.cos(i)) * ((0.5 + 0.5 * k) if ctl == "fca" else 1.0)
        return r * 0.9 if ctl == "standard" and belief == "none" and k < 1 else r

    extra = {"believed": [("weak", "weak"), ("weak", "none")]}
    path = write_sweep(tmp_path / "effectiveness-sweep.parquet", "effectiveness", [1.0, 0.5, 0.0], radius,
                       extra=extra)
    text = section(tmp_path, "effectiveness-sweep", path)
    assert "controllers designed for the true gain), FCA-MPC's domain degrades less gracefully than" in text
    assert "at k = 0 FCA-MPC's domain is 0.25 times its size at k = 1 and standard MPC's 1 times" in text
    # not knowing: FCA-MPC keeps its informed domain, standard MPC 0.9^2 = 0.81 of it
    assert "gives FCA-MPC 1 times and standard MPC 0.81 times the domain each has when it knows" in text
    assert "FCA-MPC copes with the wrong information more gracefully than standard MPC" in text
