"""``strata:K`` rays end to end: the NCR proxy, two stages, reproducible directions, the same per-ray rows."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from doa import EstimateConfig, estimate
from doa.cli.app import app
from doa.estimator.strata import MIN_RAYS, design, ncr_radii, pilot_counts, strata_count
from doa.estimator.worker import closed_loop, params_for
from doa.plant.model import resolve_plant
from doa.results.metrics import summarize

PLANTS = Path(__file__).resolve().parents[1] / "plants"
BOX6 = str(PLANTS / "box6-box.toml")  # six decoupled modes 1.05 ... 1.3: the domain is a known box
BOX6_HALF = 1 / (np.array([1.05, 1.1, 1.15, 1.2, 1.25, 1.3]) - 1)


@pytest.mark.parametrize("plant", ["admire", str(PLANTS / "spiral.toml")])
def test_ncr_radii_match_the_scalar_radius(plant):
    """The vectorised proxy is NullControllableRegion.radius, row by row (real modes and a complex pair)."""
    p = resolve_plant(plant)
    fault = next(iter(p.faults))
    ncr = closed_loop(p, fault, "fca", params_for("fca", {}), 500).ncr
    D = np.random.default_rng(0).standard_normal((300, p.n))
    D /= np.linalg.norm(D, axis=1, keepdims=True)
    want = np.array([ncr.radius(d) for d in D])
    np.testing.assert_allclose(ncr_radii(ncr, D), want, rtol=1e-13)


def test_band_counts():
    """Bands and pilot counts: at least two bands of four pilot rays; the pilot is K / 8 for large K."""
    for K in (16, 64, 256, 4096, 100_000):
        H = strata_count(K)
        p = pilot_counts(K, H)
        assert 2 <= H <= 12 and len(p) == H and min(p) >= 4 and sum(p) == max(4 * H, K // 8)
        assert 2 * sum(p) <= K


def test_band_probabilities_are_the_pools_shares():
    """The thresholds cut a fresh sample of directions in the design's shares (1/2, 1/4, ...)."""
    from doa.estimator.strata import _directions

    ncr = closed_loop(resolve_plant(BOX6), "none", "fca", params_for("fca", {}), 500).ncr
    d = design(256, 6, 3, [ncr], pool=2**15)
    w = np.asarray(d.pool_counts) / d.pool
    H = d.H
    want = np.array([0.5 ** (h + 1) for h in range(H - 1)] + [0.5 ** (H - 1)])
    fresh = np.bincount(d.band(_directions(99, 7, 0, 6)), minlength=H) / 2**14
    np.testing.assert_allclose(w, want, atol=0.02)
    np.testing.assert_allclose(fresh, w, atol=0.02)


def box6(tmp_path, K: int):
    return estimate(EstimateConfig(plant=BOX6, faults=("none",), controllers=("fca",), rays=f"strata:{K}",
                                   tol=1e-3, jobs=1, out=str(tmp_path / "s.parquet")))


def test_strata_estimate_covers_the_box_and_resumes(tmp_path):
    """The estimator end to end on the 6-D box plant: rows ok, the interval holds the box; a rerun is free."""
    df = box6(tmp_path, 32)
    assert len(df) == 32 and (df.status == "ok").all()
    s = summarize(df).iloc[0]
    truth = float(np.prod(2 * BOX6_HALF))
    assert s.volume_lo <= truth <= s.volume_hi, (s.volume_lo, truth, s.volume_hi)
    again = box6(tmp_path, 32)
    assert again.attrs["computed"] == 0
    cols = ["ray", "r_lo", "r_hi", "status"] + [f"d_{i}" for i in range(6)]
    assert again[cols].equals(df[cols])


def test_strata_rows_are_the_plain_bisection_along_their_directions(tmp_path):
    """The same rows as a directions-file estimate along the same directions (only directions change)."""
    df = box6(tmp_path, 16)
    D = df[[f"d_{i}" for i in range(6)]].to_numpy()
    path = tmp_path / "dirs.npy"
    np.save(path, D)
    plain = estimate(EstimateConfig(plant=BOX6, faults=("none",), controllers=("fca",), directions=str(path),
                                    tol=1e-3, jobs=1, out=str(tmp_path / "d.parquet")))
    for c in ("status", "decided_by", "n_sims"):
        assert plain[c].tolist() == df[c].tolist(), c
    for c in ("r_lo", "r_hi"):  # the file's rows are normalised again: the directions differ in the last bit
        np.testing.assert_allclose(plain[c], df[c], rtol=1e-12)


def test_the_pilot_alone_resumes_into_the_second_stage(tmp_path):
    """A run stopped after the pilot (its final file alone) is completed by the rerun: stage 2 only."""
    from doa.estimator.config import resolve
    from doa.estimator.strata import two_stage

    cfg = EstimateConfig(plant=BOX6, faults=("none",), controllers=("fca",), rays="strata:16", tol=1e-3,
                         jobs=1, out=str(tmp_path / "p.parquet"))
    est = resolve(cfg)
    calls = []

    def pilot_only(e):
        calls.append(e.rays.count)
        if len(calls) == 2:
            raise KeyboardInterrupt  # stopped between the stages
        return estimate(e)

    with pytest.raises(KeyboardInterrupt):
        two_stage(est, pilot_only)
    assert calls == [8, 16]
    df = estimate(cfg)
    assert df.attrs["computed"] == 8 and len(df) == 16 and sorted(df.ray) == list(range(16))


def test_strata_needs_enough_rays(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    res = CliRunner().invoke(app, ["estimate", "--plant", BOX6, "--rays", f"strata:{MIN_RAYS - 1}"])
    out = res.output.strip()
    assert res.exit_code == 2 and len(out.splitlines()) == 1, out
    assert f"expected at least {MIN_RAYS}" in out
