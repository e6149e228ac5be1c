"""Refined grid rays (--refine): where they go, the slice area against the analytic one, resume, bad input."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from doa import EstimateConfig, estimate
from doa.cli.app import app
from doa.core.errors import JobError, ResultsError
from doa.core.signals import Interrupted
from doa.estimator.refine import MAX_LEVEL, REFINE_MAX, gap_ranks, plan_round
from doa.results.metrics import shoelace, summarize
from doa.results.schema import read_metadata, read_results, to_table, write_atomic

BOX6 = str(Path(__file__).resolve().parents[1] / "plants" / "box6-box.toml")
HALF = (20.0, 10.0)  # box6-box: |x_i| < 1/(lambda_i - 1); the (y1, y2) slice is the rectangle 40 x 20
TRUE_AREA = 4 * HALF[0] * HALF[1]
CORNERS = np.array([math.atan2(HALF[1], HALF[0]) + a for a in (0, math.pi)] +
                   [math.pi - math.atan2(HALF[1], HALF[0]) + a for a in (0, math.pi)]) % (2 * math.pi)


def rect_radius(theta, a, b, phi=0.0):
    """Radius of the rectangle |u| < a, |v| < b (rotated by ``phi``) along angle ``theta``."""
    c, s = np.abs(np.cos(theta - phi)), np.abs(np.sin(theta - phi))
    with np.errstate(divide="ignore"):
        return np.minimum(np.where(c > 0, a / c, np.inf), np.where(s > 0, b / s, np.inf))


def fake_rows(pos, K, radius, status=None):
    """Rows of one loop on rays at ``pos`` (units of 2π/K) whose points lie on the curve ``radius(θ)``."""
    theta = 2 * np.pi * np.asarray(pos, float) / K
    r = radius(theta)
    return pd.DataFrame({"fault": "none", "controller": "fca", "ray": np.arange(len(pos)),
                         "status": status if status is not None else ["ok"] * len(pos),
                         "y_0": r * np.cos(theta), "y_1": r * np.sin(theta)})


def refine_offline(K, M, radius, tol=1e-3):
    """The whole refinement on exact boundary points (no simulation): the final positions."""
    pos = list(np.arange(K, dtype=float))
    while len(pos) - K < M:
        mids, _ = plan_round(fake_rows(pos, K, radius), np.array(pos), K, (0, 1), tol, M - (len(pos) - K))
        if not mids:
            break
        pos += mids
    return np.array(pos)


def polygon_area(pos, K, radius):
    theta = np.sort(2 * np.pi * np.asarray(pos) / K)
    r = radius(theta)
    return shoelace(np.column_stack([r * np.cos(theta), r * np.sin(theta)]))


@pytest.mark.parametrize("M", [16, 64])
@pytest.mark.parametrize("a,b,phi", [(20, 10, 0.0), (3, 1, 0.3), (1, 1, 0.1), (5, 4, 1.0)])
def test_refined_polygon_beats_uniform_on_rectangles(a, b, phi, M):
    """Exact points on a rectangle: the refined rays miss less area than as many uniform ones."""
    K = 16
    radius = lambda t: rect_radius(t, a, b, phi)  # noqa: E731
    pos = refine_offline(K, M, radius)
    n = len(pos)
    assert n == K + M if M == K else K < n <= K + M  # a large budget: it stops when nothing is uncertain
    true = 4 * a * b
    err_ref = true - polygon_area(pos, K, radius)
    err_uni = true - polygon_area(np.arange(n) * K / n, K, radius)
    assert 0 <= err_ref < err_uni / 2, (err_ref, err_uni)


def test_refined_rays_go_to_the_corners():
    """On the rectangle, the gap holding each corner ends far narrower than the base spacing, and most
    refined rays lie within half a base spacing of a corner (evenly spread rays: a quarter of them)."""
    K, M = 16, 16
    radius = lambda t: rect_radius(t, *HALF)  # noqa: E731
    pos = refine_offline(K, M, radius)
    theta = np.sort(2 * np.pi * pos / K)
    for c in CORNERS:
        i = np.searchsorted(theta, c)
        gap = (theta[i % len(theta)] - theta[i - 1]) % (2 * np.pi)
        assert gap <= (2 * np.pi / K) / 4 * (1 + 1e-9), np.degrees(gap)  # halved twice at least
    added = 2 * np.pi * pos[K:] / K
    near = np.min(np.abs(np.angle(np.exp(1j * (added[:, None] - CORNERS[None, :])))), axis=1)
    assert np.mean(near < np.pi / K) > 0.5  # 4 corners x one base spacing: 1/4 of the circle


def test_a_circle_is_refined_evenly_and_a_status_change_first():
    """A circle has no preferred gap; a gap where the status changes is split before any bend."""
    K = 16
    circle = lambda t: np.full_like(t, 5.0)  # noqa: E731
    _, tier, score = gap_ranks(fake_rows(np.arange(K), K, circle), np.arange(K, dtype=float), (0, 1), 1e-3)
    # the 16-gon misses 2.6 % of the disc: every gap bends alike (triangle 1/4 c² tan(2π/K), c its chord)
    chord = 2 * 5 * math.sin(math.pi / K)
    tri = chord**2 * math.tan(2 * math.pi / K) / 4
    np.testing.assert_allclose(score, tri / (1e-3 * K / 2 * 25 * math.sin(2 * math.pi / K)), rtol=1e-9)
    assert (tier == 1).all()
    status = ["ok"] * K
    status[5] = "capped"
    rows = fake_rows(np.arange(K), K, lambda t: rect_radius(t, *HALF), status)
    mids, _ = plan_round(rows, np.arange(K, dtype=float), K, (0, 1), 1e-3, 4)  # half of 4: two rays
    assert mids == [4.5, 5.5]  # the two gaps beside the capped ray, before the corners


def test_refinement_stops_at_the_minimum_spacing():
    """A radius jump (a notch) between two rays: halved MAX_LEVEL times, never closer."""
    K = 8
    step = lambda t: np.where((t > 0.3) & (t < 3.0), 2.0, 1.0)  # noqa: E731
    pos = refine_offline(K, 100, step)
    gaps = np.diff(np.sort(pos))
    assert gaps.min() >= 2.0 ** -MAX_LEVEL - 1e-12
    assert len(pos) - K < 100  # the budget is not spent on a jump that cannot be resolved


@pytest.fixture(scope="module")
def box_runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("refine")
    base = dict(plant=BOX6, controllers=("fca",), tol=1e-3, jobs=1)
    refined = estimate(EstimateConfig(**base, rays="grid:16", refine=16, out=str(tmp / "ref.parquet")))
    plain = estimate(EstimateConfig(**base, rays="grid:16", out=str(tmp / "plain.parquet")))
    uniform = estimate(EstimateConfig(**base, rays="grid:32", out=str(tmp / "uni.parquet")))
    return refined, plain, uniform, base, tmp


def test_box_slice_area_error_drops_with_refinement(box_runs):
    """The certified run: refined 16 + 16 rays against 32 uniform rays, both against the true 800."""
    refined, _, uniform, _, _ = box_runs
    assert len(refined) == 32 and (refined.status == "ok").all()
    a_ref, a_uni = (summarize(df).area.iloc[0] for df in (refined, uniform))
    assert a_ref <= TRUE_AREA and a_uni <= TRUE_AREA  # points at r_lo, inside the rectangle
    assert TRUE_AREA - a_ref < (TRUE_AREA - a_uni) / 2
    # bounded by the geometry: the polygon through the true boundary at the same angles, shrunk by (1 - tol)²
    exact = polygon_area(refined.theta.to_numpy() * 16 / (2 * np.pi), 16, lambda t: rect_radius(t, *HALF))
    assert (1 - 1e-3) ** 2 * exact * (1 - 1e-9) <= a_ref <= exact * (1 + 1e-9)


def test_refined_rows_are_ordinary_rows(box_runs):
    """The base rows equal the plain run's; refined rays have rounds >= 1, indices K.., their own angles."""
    refined, plain, _, _, _ = box_runs
    base = refined[refined.ray < 16].drop(columns=["wall_s", "refine_round"]).reset_index(drop=True)
    pd.testing.assert_frame_equal(base, plain.drop(columns="wall_s").reset_index(drop=True))
    extra = refined[refined.ray >= 16]
    assert (extra.refine_round >= 1).all() and (refined[refined.ray < 16].refine_round == 0).all()
    assert extra.refine_round.is_monotonic_increasing
    assert not np.isin(extra.theta, plain.theta).any() and extra.theta.is_unique
    assert "refine_round" not in plain.columns and "refine" not in plain.attrs["config"]
    assert refined.attrs["config"]["refine"] == 16
    s_ref, s_plain = summarize(refined).iloc[0], summarize(plain).iloc[0]  # ray means: over the base rays
    assert s_ref.mean_r_over_ncr == s_plain.mean_r_over_ncr and s_ref.rays == 32 and s_plain.rays == 16


def test_interrupted_refined_run_resumes_the_same(box_runs):
    """Stopped mid-way through a refinement round; the rerun computes only the rest, same rows and angles."""
    refined, _, _, base, tmp = box_runs
    out = str(tmp / "resume.parquet")
    cfg = EstimateConfig(**base, rays="grid:16", refine=16, out=out)
    seen = {"n": 0}

    def stop_in_round_two(done, total):
        seen["n"] = done
        if total > 24 and done >= 26:  # the base rays and round one (8 rays) are done
            raise KeyboardInterrupt

    with pytest.raises(Interrupted):
        estimate(cfg, progress=stop_in_round_two)
    resumed = estimate(cfg)
    assert 0 < resumed.attrs["computed"] < 32 - 24
    pd.testing.assert_frame_equal(resumed.drop(columns="wall_s"), refined.drop(columns="wall_s"))


def test_refine_bad_values(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for args, want in [(["--refine", "-1"], "refine: got -1"),
                       (["--refine", str(REFINE_MAX + 1)], f"in 0..{REFINE_MAX}"),
                       (["--refine", "4", "--rays", "sphere:8"], "expected grid:K rays"),
                       (["--refine", "4", "--rays", "grid:2"], "at least grid:3")]:
        res = CliRunner().invoke(app, ["estimate", "--plant", BOX6, "--quiet", "--no-figure", *args])
        assert res.exit_code == 2, res.output
        assert want in res.output and len(res.output.strip().splitlines()) == 1, res.output
    for value, want in [('"x"', "field 'estimate.refine'"), ("-3", "refine: got -3")]:
        (tmp_path / "job.toml").write_text(f'[estimate]\nplant = "mimo2x5"\nrefine = {value}\n')
        res = CliRunner().invoke(app, ["run", "job.toml", "--quiet"])
        assert res.exit_code == 2 and want in res.output, res.output
    (tmp_path / "sweep.toml").write_text('[sweep]\nplant = "mimo2x5"\nrefine = 4\n'
                                         'grid = { limit_scale = [1.0] }\n')
    res = CliRunner().invoke(app, ["run", "sweep.toml", "--quiet"])
    assert res.exit_code == 2 and "sweep.refine" in res.output, res.output
    with pytest.raises(JobError, match="refine: got True"):
        EstimateConfig(plant="mimo2x5", refine=True).validate()


def test_refined_file_checks_and_figure(box_runs, tmp_path):
    """A stored refine_round must match the ray (base: 0); the figure counts the refined rays."""
    refined, _, _, _, tmp = box_runs
    path = Path(refined.attrs["path"])
    back = read_results(path)
    pd.testing.assert_frame_equal(back, refined)
    bad = refined.assign(refine_round=np.where(refined.ray == 3, 1, refined.refine_round).astype("int32"))
    sch = __import__("pyarrow").parquet.read_schema(path)
    meta = {k: v for k, v in read_metadata(path).items() if k not in ("schema", "rows_digest", "digest")}
    write_atomic(to_table(bad, sch.remove_metadata(), meta), tmp_path / "bad.parquet")
    with pytest.raises(ResultsError, match="refine_round"):
        read_results(tmp_path / "bad.parquet")
    from doa.figures.domain import plot_doa, pyplot

    fig = plot_doa(refined, "none")
    labels = fig.axes[0].get_legend_handles_labels()[1]
    assert any("16 of 32 rays added where the boundary was uncertain" in t for t in labels), labels
    pyplot().close(fig)


# slow: the fast twin is tests/estimator/test_refine.py::test_interrupted_refined_run_resumes_the_same
@pytest.mark.slow
@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs SIGKILL")
def test_killed_refined_job_resumes(tmp_path, monkeypatch):
    """A `doa run` of a refined [estimate] job killed (SIGKILL) once refined rows are stored; the rerun
    computes only the missing rays and gives the rows of an uninterrupted run."""
    (tmp_path / "box6-box.toml").write_text(Path(BOX6).read_text())  # job paths stay under the job's folder
    job = ('[estimate]\nplant = "box6-box.toml"\ncontrollers = ["fca", "standard"]\nrays = "grid:12"\n'
           'refine = 12\njobs = 1\nout = "results/kill.parquet"\n')
    (tmp_path / "job.toml").write_text(job)
    parts = tmp_path / "results" / "kill.parquet.parts"
    env = {**os.environ, "DOA_FLUSH_SECONDS": "0.1"}
    proc = subprocess.Popen([sys.executable, "-m", "doa", "run", "job.toml", "--quiet", "--no-figure"],
                            cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)

    def stored_rays():
        rays = []
        for p in parts.rglob("part-*.parquet"):
            try:
                rays += pq.read_table(p, columns=["ray"]).column("ray").to_pylist()
            except OSError:  # renamed into place meanwhile
                pass
        return rays

    deadline = time.monotonic() + 180
    while time.monotonic() < deadline and sum(r >= 12 for r in stored_rays()) < 2:
        assert proc.poll() is None, proc.stderr.read().decode()
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    before = len(stored_rays())
    assert not (tmp_path / "results" / "kill.parquet").exists()
    assert 24 < before < 48, before  # the base rays and part of the refinement

    monkeypatch.chdir(tmp_path)
    res = CliRunner().invoke(app, ["run", "job.toml", "--quiet", "--no-figure"])
    assert res.exit_code == 0, res.output
    resumed = read_results(tmp_path / "results" / "kill.parquet")
    n = len(resumed)
    assert f"{n - before} rays computed" in res.stdout
    fresh = estimate(EstimateConfig(plant=BOX6, rays="grid:12", refine=12, jobs=1,
                                    out=str(tmp_path / "fresh.parquet")))
    pd.testing.assert_frame_equal(resumed.drop(columns="wall_s"), fresh.drop(columns="wall_s"))
    assert n == 2 * 24  # the budget spent: 12 refined rays for each controller
