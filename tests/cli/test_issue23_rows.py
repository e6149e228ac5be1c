"""Rows of issue 23's tables whose first tests did not fail on the code the issue was filed against.

Each test here fails on that code (checked by running the row's reproduction against it) and passes now.
"""

from __future__ import annotations

import numpy as np
import pytest

from doa.core.errors import JobError
from tests.cli_runner import cli_in as _cli


def test_an_empty_npy_direction_file_is_refused(tmp_path):
    """The row's case: an empty .npy of the plant's width ran, exit 0 with 0 rows (an empty .csv was refused
    already, for its width)."""
    np.save(tmp_path / "d.npy", np.zeros((0, 14)))
    res = _cli(["estimate", "--directions", "d.npy", "--no-figure", "--out", "r.parquet"], tmp_path)
    assert res.exit_code == 2, res.output
    assert res.output.strip() == ("doa: error: d.npy: no directions in the file, expected at least one row "
                                  "of 14 numbers")
    assert not (tmp_path / "r.parquet").exists()


@pytest.mark.parametrize("value", ["yes", 1, None])
def test_force_in_the_api_is_a_boolean(value):
    """``EstimateConfig(force="yes")`` was taken as true (any truthy value), as ``rates`` no longer is."""
    from doa import EstimateConfig

    with pytest.raises(JobError, match=f"force: got {value!r}, expected true or false"):
        EstimateConfig(plant="mimo2x5", force=value).validate()
    EstimateConfig(plant="mimo2x5", force=True).validate()


def test_bit_flips_in_a_margin_file_are_never_read_as_other_values(tmp_path):
    """The row's margin half: 18 of 606 flipped copies read back other values and 117 raised raw exceptions
    before; now every flipped copy is refused with a ResultsError or reads back the same rows."""
    from doa.core.errors import ResultsError
    from doa.margin.table import margin_frame, read_margins, row_template

    class Scan:
        name, scalar, unit, point = "s", "x0_scale", "× x0", 1.0

    class Job:
        raw, plant = {"name": "m"}, None

    rows = [dict(row_template(Scan, "p", "none", "fca", "fca", "largest"), threshold=1.5 + i, status="ok")
            for i in range(3)]
    path = tmp_path / "m.parquet"
    margin_frame(rows, Job, path)
    data, good = path.read_bytes(), read_margins(path)
    tried = changed = 0
    for pos in range(0, len(data), max(1, len(data) // 60)):  # ~120 copies, spread over the file
        for bit in (0, 5):
            flipped = bytearray(data)
            flipped[pos] ^= 1 << bit
            path.write_bytes(bytes(flipped))
            tried += 1
            try:
                df = read_margins(path)
            except ResultsError:
                continue
            changed += not (df.columns.equals(good.columns) and df.equals(good))
    assert tried > 100 and changed == 0
