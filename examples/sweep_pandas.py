"""A small ``[sweep]`` job and its results analysed with pandas: a table (groupby) and a plot (matplotlib).

The job moves the stuck position of mimo2x5's actuator 2 (the plant's ``stuck`` fault) over three values and
estimates both controllers on 8 grid rays per point.  The results file is read back with a plain
``pandas.read_parquet``; its columns are those of the README's "Results file" table plus one column per
swept parameter (here ``stuck_position``).  The script computes each domain's projected area itself
(shoelace through the boundary points ``y_0, y_1`` in the order of ``theta``), checks it against
``doa summarize``'s ``area`` column and exits non-zero when they differ or a ray did not end ``ok``.

Run: ``python examples/sweep_pandas.py`` (output under ``$DOA_EXAMPLES_OUT`` or results/examples/).
"""

import os
import sys
import tomllib
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from doa.results.metrics import summarize_file  # noqa: E402
from doa.sweep.sweeps import run_sweep, sweep_from_table  # noqa: E402

OUT = Path(os.environ.get("DOA_EXAMPLES_OUT", "results/examples"))
RESULTS = OUT / "stuck-position-sweep.parquet"

JOB = f"""
[sweep]
plant = "mimo2x5"
faults = ["stuck"]
controllers = ["fca", "standard"]
rays = "grid:8"
tol = 1e-2
jobs = 1
out = "{RESULTS.resolve().as_posix()}"  # job paths resolve against the job file: give it whole
[sweep.grid]
stuck_position = [-0.5, 0.0, 0.5]     # actuator 2 (1-based, as in the plant file) stuck there
"""

sweep, _ = sweep_from_table(tomllib.loads(JOB)["sweep"], Path("examples/sweep_pandas.py"))
run_sweep(sweep)

df = pd.read_parquet(RESULTS)


def shoelace(part: pd.DataFrame) -> float:
    """Area of the polygon through the rays' boundary points, taken in the order of their angle theta."""
    p = part.sort_values("theta")[["y_0", "y_1"]].to_numpy()
    x, y = p[:, 0], p[:, 1]
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


df["r_over_ncr"] = (df.r_lo / df.r_ncr).where(np.isfinite(df.r_ncr))  # NaN where the NCR is unbounded
groups = df.groupby(["stuck_position", "controller"])
table = groups.agg(rays=("ray", "size"), ok=("status", lambda s: int((s == "ok").sum())),
                   r_lo_median=("r_lo", "median"), mean_r_over_ncr=("r_over_ncr", "mean"))
table["area"] = groups[["theta", "y_0", "y_1"]].apply(shoelace)
print(table.round(4).to_string())

fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
for ctl, part in table.reset_index().groupby("controller"):
    axes[0].plot(part.stuck_position, part.area, "o-", label=ctl)
    axes[1].plot(part.stuck_position, part.r_lo_median, "o-", label=ctl)
axes[0].set_ylabel("projected domain area (y1, y2)")
axes[1].set_ylabel("median r_lo over the rays")
for ax in axes:
    ax.set_xlabel("stuck position of actuator 2")
    ax.grid(True, alpha=0.3)
    ax.legend()
fig.suptitle("mimo2x5, actuator 2 stuck: domain size against the stuck position")
fig.tight_layout()
figure = OUT / "stuck-position-sweep.png"
fig.savefig(figure, dpi=120)
print(f"wrote {RESULTS} ({len(df)} rows) and {figure}")

summary = summarize_file(RESULTS).set_index(["stuck_position", "controller"])
failures = []
if not (df.status == "ok").all():
    failures.append(f"rays not ok: {df.status.value_counts().to_dict()}")
if not np.allclose(table.area, summary.loc[table.index, "area"], rtol=1e-12, atol=0):
    failures.append("the shoelace area computed here differs from the summary's 'area' column")
if not np.allclose(table.mean_r_over_ncr, summary.loc[table.index, "mean_r_over_ncr"], rtol=1e-12, atol=0):
    failures.append("the mean r_lo / r_ncr computed here differs from the summary's")
if failures:
    sys.exit("check failed: " + "; ".join(failures))
print("checks passed: areas and mean r_lo / r_ncr equal the summary's")
