"""Results natural in pandas: attrs after a plain read_parquet, theta's unit, columns named after the
plant."""

from __future__ import annotations

import pandas as pd
import pyarrow.parquet as pq
import pytest

from doa import EstimateConfig, estimate
from doa.core.errors import ResultsError
from doa.results.schema import with_names


@pytest.fixture(scope="module")
def admire_file(tmp_path_factory):
    out = tmp_path_factory.mktemp("pd") / "admire.parquet"
    estimate(EstimateConfig(plant="admire", faults=("none",), controllers=("fca",), rays="grid:4", tol=0.1,
                            jobs=1, out=str(out)))
    return out


def test_plain_read_parquet_has_the_metadata(admire_file):
    df = pd.read_parquet(admire_file)  # no pyarrow call, no doa import needed to read it
    assert df.attrs["config"]["plant"] == "admire" and df.attrs["config"]["tol"] == 0.1
    assert len(df.attrs["config_hash"]) == 16 and len(df.attrs["plant_hash"]) == 64
    assert df.attrs["names"] == {"states": ["alpha", "beta", "p", "q", "r"], "outputs": ["p", "q", "r"],
                                 "actuators": ["canard", "right_elevon", "left_elevon", "rudder"]}
    assert df.attrs["units"]["theta"] == "rad"
    assert len(df.attrs["output_matrix"]) == 3


def test_theta_is_stated_in_radians_in_the_schema(admire_file):
    field = pq.read_schema(admire_file).field("theta")
    assert field.metadata[b"unit"] == b"rad"
    df = pd.read_parquet(admire_file)
    assert df.theta.between(0, 2 * 3.141592653589794).all()


def test_with_names_renames_after_the_plant(admire_file):
    df = with_names(pd.read_parquet(admire_file))
    for col in ("x_alpha", "x_r", "d_beta", "y_p", "y_r", "yncr_q"):
        assert col in df.columns, col
    assert "x_0" not in df.columns and "y_0" not in df.columns
    raw = pd.read_parquet(admire_file)
    assert (df.x_alpha == raw.x_0).all() and (df.y_q == raw.y_1).all()
    with pytest.raises(ResultsError, match="no attrs\\['names'\\]"):
        with_names(pd.DataFrame({"x_0": [1.0]}))
