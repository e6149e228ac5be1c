"""A sweep refuses ``strata:K`` rays, from a job file and from Python.

Each estimate of a strata run allocates its second stage from its own pilot, so the points of a sweep and
its two controllers would search different directions under the same ray ids, and the merged file would
lose the design its weights come from (its summaries would silently be unweighted).
"""

import pytest

from doa.core.errors import JobError
from doa.estimator.config import EstimateConfig
from doa.sweep.sweeps import Sweep, check_sweep_rays, sweep_from_table


def test_a_sweep_job_with_strata_rays_is_refused_naming_its_file(tmp_path):
    job = tmp_path / "sw.toml"
    table = {"plant": "mimo2x5", "faults": ["stuck"], "rays": "strata:64", "grid": {"horizon": [5, 10]}}
    with pytest.raises(JobError, match=r"sw\.toml: rays: got 'strata:64' in a sweep"):
        sweep_from_table(table, job)


def test_the_python_sweep_refuses_strata_rays_and_takes_sphere_rays():
    base = EstimateConfig(plant="mimo2x5", faults=("stuck",), rays="strata:64")
    with pytest.raises(JobError, match="in a sweep"):
        Sweep(base, ("horizon",), ({"horizon": 5},))
    check_sweep_rays(EstimateConfig(plant="mimo2x5", faults=("stuck",), rays="sphere:64"))  # no error
