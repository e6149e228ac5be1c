"""Property: random bytes of a part file or a final file corrupted, 100 times, never give a wrong number.

Each time the outcome is either a one-line error naming the file, or rows equal to an uncorrupted run
(recomputed where the damaged file was moved aside, or read as they were where the damage hit bytes no
reader uses).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from doa import EstimateConfig, estimate
from doa.core.errors import DoaError
from doa.estimator.batch import BELIEF_COLUMNS, estimate_metadata
from doa.estimator.config import resolve
from doa.estimator.store import PartStore
from doa.results.schema import read_results, schema

TRIALS = 200
TINY = dict(plant="mimo2x5", faults=("stuck",), controllers=("fca",), rays="grid:4", tol=0.1, jobs=1)


@pytest.fixture(scope="module")
def pristine(tmp_path_factory):
    """An uncorrupted final file and one part file (two of its four rows), as bytes."""
    folder = tmp_path_factory.mktemp("pristine")
    ref = estimate(EstimateConfig(**TINY, out=str(folder / "ref.parquet")))
    cfg = EstimateConfig(**TINY, out=str(folder / "p.parquet"))
    est = resolve(cfg)
    store = PartStore(est, folder / "p.parquet", schema(14, 2, BELIEF_COLUMNS), estimate_metadata(est), print)
    store.write_part(ref.iloc[:2].to_dict("records"))
    part = next(store.parts.glob("part-*.parquet"))
    return ref, Path(ref.attrs["path"]).read_bytes(), part.read_bytes(), part.name


def _corrupt(data: bytes, rng) -> bytes:
    out = bytearray(data)
    for pos in rng.choice(len(out), size=rng.integers(1, 5), replace=False):
        out[pos] ^= int(rng.integers(1, 256))
    return bytes(out)


def _rows(df: pd.DataFrame) -> pd.DataFrame:
    return df.drop(columns="wall_s").reset_index(drop=True)


def _one_line_naming(exc: Exception, *paths: Path) -> bool:
    text = str(exc)
    return "\n" not in text and any(str(p) in text for p in paths)


# 24 trials in the default run, 200 more (other corruptions: another seed) in the slow set
@pytest.mark.parametrize("trials, seed", [(24, 13), pytest.param(TRIALS, 14, marks=pytest.mark.slow)])
def test_random_corruption_never_gives_a_wrong_number(tmp_path, pristine, trials, seed):
    ref, final_bytes, part_bytes, part_name = pristine
    rng = np.random.default_rng(seed)
    seen = {"error": 0, "recomputed": 0, "intact": 0}
    for trial in range(trials):
        out = tmp_path / f"c{trial}.parquet"
        cfg = EstimateConfig(**TINY, out=str(out))
        if trial % 2 == 0:  # a damaged part file left by a killed run
            part = out.parent / f"{out.name}.parts" / resolve(cfg).config_hash / part_name
            part.parent.mkdir(parents=True)
            part.write_bytes(_corrupt(part_bytes, rng))
            damaged = part
        else:  # a damaged final file: read it, then rerun the estimate on it
            out.write_bytes(_corrupt(final_bytes, rng))
            damaged = out
            try:
                df = read_results(out)
            except DoaError as exc:
                assert _one_line_naming(exc, out), exc
            else:  # the damage hit bytes no reader uses: every value and every attribute is intact
                pd.testing.assert_frame_equal(df, ref.drop(columns=[]).reset_index(drop=True),
                                              check_like=False)
                assert {k: df.attrs[k] for k in ("config", "config_hash", "names", "units",
                                                 "output_matrix")} == \
                       {k: ref.attrs[k] for k in ("config", "config_hash", "names", "units", "output_matrix")}
        notes = []
        try:
            df = estimate(cfg, notes=notes.append)
        except DoaError as exc:
            assert _one_line_naming(exc, damaged, out), exc
            seen["error"] += 1
            continue
        pd.testing.assert_frame_equal(_rows(df), _rows(ref))
        assert (df.wall_s >= 0).all() and np.isfinite(df.wall_s).all()
        if notes:
            assert all(_one_line_naming(n, damaged) for n in notes), notes
        seen["recomputed" if df.attrs["computed"] else "intact"] += 1
    assert sum(seen.values()) == trials
    assert seen["recomputed"] > 0  # the property really exercised the recovery path
