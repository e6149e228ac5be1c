"""What a fresh ``doa estimate`` process imports before its first ray: not pandas, pyarrow, joblib,
matplotlib.

They are needed later (the first part file, the pool, the figures), so the first ray does not wait for them.
"""

import json
import os
import subprocess
import sys

HEAVY = ("pandas", "pyarrow", "joblib", "matplotlib")

_HOOK = """
import json, os, sys
import doa.estimator.worker as worker
search = worker.search_ray
def first(*args, **kwargs):
    res = search(*args, **kwargs)
    print(json.dumps(sorted(m for m in %r if m in sys.modules)), flush=True)
    os._exit(0)
worker.search_ray = first
from doa.cli.app import main
sys.argv = ["doa", "estimate", "--plant", "mimo2x5", "--fault", "stuck", "--rays", "grid:2", "--jobs", "1",
            "--quiet", "--out", sys.argv[1]]
main()
""" % (HEAVY,)


def test_first_ray_needs_no_pandas_pyarrow_joblib_or_matplotlib(tmp_path):
    out = tmp_path / "first.parquet"
    proc = subprocess.run([sys.executable, "-c", _HOOK, str(out)], capture_output=True, text=True,
                          env={**os.environ, "MPLBACKEND": "Agg"}, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout.strip().splitlines()[-1]) == []
    assert not out.exists()  # the first ray came before anything was written


def test_the_same_estimate_writes_its_rows(tmp_path):
    """Without the hook the deferred imports happen where the rows are written: a complete results file."""
    from doa.estimator.batch import EstimateConfig, estimate

    df = estimate(EstimateConfig(plant="mimo2x5", faults=("stuck",), rays="grid:2", jobs=1,
                                 out=str(tmp_path / "r.parquet")))
    assert len(df) == 4 and set(df.status) == {"ok"} and (tmp_path / "r.parquet").is_file()
