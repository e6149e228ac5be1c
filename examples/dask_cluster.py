"""An estimate on a Dask cluster: here a two-worker LocalCluster, the same as a real scheduler address.

The rays go to the cluster's workers through joblib's Dask backend (one task per ray); this process writes
the results.  The script runs the same estimate locally with joblib and exits non-zero unless both give the
same rows (the wall-time column aside) and the same configuration hash.  On a real cluster, start
``dask scheduler`` and ``dask worker tcp://HOST:8786`` on machines that have doa installed and pass
``scheduler="tcp://HOST:8786"`` instead.

Run: ``python examples/dask_cluster.py`` (output under ``$DOA_EXAMPLES_OUT`` or results/examples/).
"""

import os
import sys
from pathlib import Path

import pandas as pd
from distributed import Client, LocalCluster, get_task_stream

from doa import EstimateConfig, estimate

OUT = Path(os.environ.get("DOA_EXAMPLES_OUT", "results/examples"))


def main() -> int:
    """Estimate on the cluster and locally; compare."""
    base = dict(plant="mimo2x5", faults=("stuck",), rays="grid:8", tol=1e-2)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster, Client(cluster) as client:
        print(f"cluster {cluster.scheduler_address}: {len(client.scheduler_info()['workers'])} workers")
        with get_task_stream(client) as stream:  # records the tasks the workers ran
            on_dask = estimate(EstimateConfig(**base, backend="dask", scheduler=cluster.scheduler_address,
                                              out=str(OUT / "dask-mimo2x5-stuck.parquet")))
        workers = {task["worker"] for task in stream.data}
    local = estimate(EstimateConfig(**base, jobs=1, out=str(OUT / "local-mimo2x5-stuck.parquet")))
    print(on_dask.groupby("controller").r_lo.describe()[["count", "min", "50%", "max"]].round(3).to_string())
    print(f"wrote {on_dask.attrs['path']} and {local.attrs['path']} ({len(local)} rows each)")
    try:
        pd.testing.assert_frame_equal(on_dask.drop(columns="wall_s"), local.drop(columns="wall_s"))
    except AssertionError as exc:
        print(f"check failed: the Dask rows differ from the local rows\n{exc}", file=sys.stderr)
        return 1
    if not stream.data:
        print("check failed: no task ran on the cluster", file=sys.stderr)
        return 1
    if on_dask.attrs["config_hash"] != local.attrs["config_hash"]:
        print("check failed: the configuration hashes differ", file=sys.stderr)
        return 1
    print(f"checks passed: {len(local)} identical rows on Dask ({len(stream.data)} tasks on {len(workers)} "
          f"workers) and locally, config hash {local.attrs['config_hash']}")
    return 0


if __name__ == "__main__":  # the cluster's worker processes import this file: start it only here
    sys.exit(main())
