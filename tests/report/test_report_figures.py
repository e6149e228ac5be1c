"""Figs. 10-12 in the report: PNG links to files that exist, the true projection.

The linked PNGs are committed (.gitignore keeps PNGs).
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from doa.estimator.batch import EstimateConfig, estimate
from doa.estimator.config import resolve
from doa.estimator.projection import project
from doa.report.claims import Evidence
from doa.report.domain import example3_section

from ..conftest import REPO


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    d = tmp_path_factory.mktemp("fig")
    kw = dict(plant="mimo2x5", faults=("stuck",), tol=0.05, jobs=1, max_steps=400)
    sl = estimate(EstimateConfig(rays="grid:6", out=str(d / "slice.parquet"), **kw))
    cfg = EstimateConfig(rays="sphere:4", out=str(d / "proj.parquet"), **kw)
    pr = estimate(cfg)
    support = project(resolve(cfg), pr, angles=4, evals=2)
    return sl, pr, support


@pytest.mark.parametrize("with_support", [False, True])
def test_figs10_12_are_linked_as_png_files_that_exist(small, tmp_path, with_support):
    sl, pr, support = small
    ev = Evidence(ex1={}, ex2={}, margins=None, slice=sl, projection=pr,
                  support=support if with_support else None)
    figdir = tmp_path / "figures"
    lines = example3_section(ev, figdir, lambda p: Path(p).relative_to(tmp_path).as_posix())
    links = re.findall(r"!\[Fig\. 12\]\(([^)]+)\)", "\n".join(lines))
    assert links == ["figures/fig12-stuck-projection-slice.png"]
    assert (tmp_path / links[0]).is_file() and not list(figdir.glob("*.svg"))
    text = "\n".join(lines)
    assert "hull of sampled points" in text and ("projection (inner)" in text) == with_support


def test_report_pngs_are_not_ignored_by_git():
    ignored = [ln.strip() for ln in (REPO / ".gitignore").read_text().splitlines()]
    assert "reports/figures/*.svg" in ignored or not any("svg" in ln for ln in ignored)
    assert not any(ln in ("*.png", "reports/figures/*.png", "reports/figures/", "reports/") for ln in ignored)
    report = (REPO / "reports" / "REPORT.md").read_text()
    figs = re.findall(r"!\[Fig\. 1[0-2]\]\(([^)]+)\)", report)
    assert figs and all(f.endswith(".png") for f in figs), figs  # the committed report links PNGs
