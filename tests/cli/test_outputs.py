"""Where the tool writes and how: one atomic writer (mode from the umask, nothing half-written), figures
beside their results file and named after it, ``reports/`` left to ``doa report``."""

import os
import stat

import pyarrow as pa
import pytest
from typer.testing import CliRunner

from doa.cli.app import app
from doa.core.atomic import atomic_path, save_figure, write_bytes, write_text
from doa.estimator.batch import EstimateConfig, estimate
from doa.results.schema import read_results, write_atomic


def _mode(path):
    return stat.S_IMODE(os.stat(path).st_mode)


@pytest.fixture
def umask():
    old = os.umask(0o022)
    yield lambda m: os.umask(m)
    os.umask(old)


@pytest.mark.parametrize("mask", [0o022, 0o077, 0o002])
def test_files_get_the_mode_of_the_umask(tmp_path, umask, mask):
    umask(mask)
    expected = 0o666 & ~mask
    assert _mode(write_text(tmp_path / "a.md", "x\n")) == expected
    assert _mode(write_atomic(pa.table({"a": [1, 2]}), tmp_path / "t.parquet")) == expected
    from doa.figures.domain import pyplot

    fig = pyplot().figure()
    assert _mode(save_figure(fig, tmp_path / "f.png")) == expected
    pyplot().close(fig)


def test_replace_is_whole_and_a_failed_write_leaves_the_old_file(tmp_path):
    p = write_bytes(tmp_path / "sub" / "x.bin", b"old")  # the folder is created
    assert p.read_bytes() == b"old"
    with pytest.raises(RuntimeError):
        with atomic_path(p) as tmp:
            tmp.write_bytes(b"half")
            raise RuntimeError("writer died")
    assert p.read_bytes() == b"old"
    assert sorted(q.name for q in p.parent.iterdir()) == ["x.bin"]  # no temporary left behind
    write_bytes(p, b"new")
    assert p.read_bytes() == b"new" and sorted(q.name for q in p.parent.iterdir()) == ["x.bin"]


def test_figures_are_real_files_of_their_format(tmp_path):
    from doa.figures.domain import pyplot

    fig = pyplot().figure()
    fig.add_subplot().plot([0, 1], [1, 0])
    assert save_figure(fig, tmp_path / "f.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert b"<svg" in save_figure(fig, tmp_path / "f.svg").read_bytes()[:400]
    pyplot().close(fig)


def test_plot_writes_beside_its_results_named_after_them_never_into_reports(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    data = tmp_path / "data"
    for name, rays in (("coarse", "grid:4"), ("fine", "grid:6")):  # two results files of one plant
        estimate(EstimateConfig(plant="mimo2x5", faults=("stuck",), rays=rays, tol=0.05, jobs=1,
                                out=str(data / f"{name}.parquet")))
    runner = CliRunner()
    for name in ("coarse", "fine"):
        res = runner.invoke(app, ["plot", str(data / f"{name}.parquet")])
        assert res.exit_code == 0, res.output
    assert not (tmp_path / "reports").exists()
    for name in ("coarse", "fine"):
        for suffix in ("stuck.png", "summary.md"):
            assert (data / f"doa-{name}-{suffix}").stat().st_size > 0
        assert not (data / f"doa-{name}-stuck.svg").exists()  # SVG only on request
    # each file keeps its own figures: the summaries count their own rays
    rays = {name: (data / f"doa-{name}-summary.md").read_text().splitlines()[2].split("|")[3].strip()
            for name in ("coarse", "fine")}
    assert rays == {"coarse": "4", "fine": "6"}
    assert (data / "doa-coarse-stuck.png").read_bytes() != (data / "doa-fine-stuck.png").read_bytes()
    assert len(read_results(data / "fine.parquet")) == 2 * 6
    res = runner.invoke(app, ["plot", str(data / "fine.parquet"), "--out-dir", "elsewhere", "--svg"])
    assert res.exit_code == 0 and (tmp_path / "elsewhere" / "doa-fine-stuck.png").is_file()
    assert b"<svg" in (tmp_path / "elsewhere" / "doa-fine-stuck.svg").read_bytes()[:400]


def test_summary_columns_are_the_documented_ones():
    """The README's metrics table names every column the summary can have (one place for the names)."""
    from doa.results.metrics import BRIEF_COLUMNS, METRIC_COLUMNS

    from ..conftest import REPO

    readme = REPO / "README.md"
    text = readme.read_text().split("## Sweeps and domain-size metrics")[1].split("\n## ")[0]
    table = " ".join(ln for ln in text.splitlines() if ln.startswith("|"))
    missing = [c for c in METRIC_COLUMNS if f"`{c}`" not in table]
    assert not missing, missing
    assert set(BRIEF_COLUMNS) <= set(METRIC_COLUMNS)
