"""Robustness tables: domain size against a disturbance scale and a model-mismatch scale (docs/theory.md §13).

For each plant and controller (FCA-MPC, standard MPC and their terminal variants), fault ``none``:

* disturbance: ``x+ = A x + B_v v + B_v w`` (a virtual-control disturbance, e.g. a gust moment) with ``w`` in
  the box ``±s h``, ``h_i`` the half-width of the attainable ``v_i`` (fault-free); rows ``ok_simulated``;
* mismatch: the loop runs on ``A_true = c A`` (the controllers designed on ``A``); rows certified.

Printed: per setting the mean ``r_lo`` over the rays relative to the controller's own undisturbed, matched
estimate, and the mean ``r_lo`` itself.  Run from the repository root: ``python reports/robustness_tables.py admire --rays grid:4`` (results under results/).
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from doa import EstimateConfig, estimate
from doa.controllers.protocols import attainable_range
from doa.plant.disturbances import DisturbanceSet
from doa.plant.model import load_plant

CONTROLLERS = ("fca", "standard", "fca-terminal", "standard-terminal")


def with_disturbance(plant):
    """``plant`` with the set ``vbox``: ``E = B_v``, ``w`` in ``±h`` (attainable half-widths, fault-free)."""
    lo, hi = plant.fault("none").pinned()
    h = np.array([attainable_range(plant.B, lo, hi, 0.0, e)[1] for e in np.eye(plant.d)])
    dist = DisturbanceSet("vbox", plant.Bv.copy(), -h, h, "virtual-control disturbance, attainable half-widths")
    return dataclasses.replace(plant, disturbances={"vbox": dist})


def scaled_A(plant, c: float):
    """The plant with ``A`` scaled by ``c`` (a distinct content hash: a different true plant)."""
    return dataclasses.replace(plant, A=c * plant.A, name=f"{plant.name}-A{c:g}",
                               content_hash=f"{plant.content_hash}-A{c!r}")


def mean_r(plant, rays, out, **kw) -> dict:
    df = estimate(EstimateConfig(plant=plant, faults=("none",), controllers=CONTROLLERS, rays=rays, jobs=2,
                                 out=out, **kw))
    return {c: (float(g.r_lo.mean()), "/".join(sorted(set(g.status)))) for c, g in df.groupby("controller")}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("plant")
    ap.add_argument("--rays", default="grid:8")
    ap.add_argument("--scales", default="0.02,0.05,0.1")
    ap.add_argument("--mismatch", default="1.01,1.02,1.05")
    args = ap.parse_args()
    plant = with_disturbance(load_plant(args.plant))
    t0 = time.perf_counter()
    base = mean_r(plant, args.rays, f"results/robust-{plant.name}-base.parquet")
    print(f"| {plant.name} | setting | " + " | ".join(CONTROLLERS) + " |")
    print("|---|---|" + "---|" * len(CONTROLLERS))
    print(f"| | nominal (mean r_lo) | " + " | ".join(f"{base[c][0]:.4g}" for c in CONTROLLERS) + " |")
    for s in (float(v) for v in args.scales.split(",")):
        t = time.perf_counter()
        res = mean_r(plant, args.rays, f"results/robust-{plant.name}-w{s:g}.parquet",
                     disturbances=("vbox",), disturbance_scale=s)
        cells = [f"{res[c][0] / base[c][0]:.3f} ({res[c][1]})" for c in CONTROLLERS]
        print(f"| | disturbance s = {s:g} ({time.perf_counter() - t:.0f} s) | " + " | ".join(cells) + " |")
    for c_ in (float(v) for v in args.mismatch.split(",")):
        t = time.perf_counter()
        res = mean_r(plant, args.rays, f"results/robust-{plant.name}-A{c_:g}.parquet", true_plant=scaled_A(plant, c_))
        cells = [f"{res[c][0] / base[c][0]:.3f} ({res[c][1]})" for c in CONTROLLERS]
        print(f"| | A_true = {c_:g} A ({time.perf_counter() - t:.0f} s) | " + " | ".join(cells) + " |")
    print(f"total {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
