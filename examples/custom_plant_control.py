"""A plant of your own from python-control, its domains of attraction, and a figure.

The plant: two coupled states ``p`` (unstable, pole +0.3 1/s) and ``w`` (stable, pole -0.5 1/s), pushed by
three reversible actuators through v = B u (the third one acts on both states), limits [-1, 1], sampled
at 0.1 s with a zero-order hold.  Fault ``stuck``: actuator 3 stuck at +0.3.

Any linear plant works (``Plant.from_control`` takes any python-control or scipy state space).  This one
has a real anti-stable mode, so every ray ends ``ok`` with a certified bracket after a few simulations and
the script finishes in seconds.  A plant without one (the double integrator of
``plants/thrusters3.toml``, every eigenvalue on the unit circle) has no finite bound: its rays certify a
converging radius, then stop ``undecided`` at the step budget (``doa estimate --plant thrusters3 --fault
stuck --rays grid:8``: 16 rays, all undecided, 33 s on two cores).

The script checks the estimate against theory and exits non-zero when a check fails:
standard MPC's NCR bound along each ray equals the bound computed here from the unstable mode alone
(numpy), no controller converges beyond its bound, and FCA-MPC's bound lies inside standard MPC's.

Run: ``python examples/custom_plant_control.py`` (output under ``$DOA_EXAMPLES_OUT`` or results/examples/).
"""

import os
import sys
from pathlib import Path

import control
import numpy as np

from doa import EstimateConfig, estimate
from doa.figures.domain import write_figures
from doa.plant.model import Plant

OUT = Path(os.environ.get("DOA_EXAMPLES_OUT", "results/examples"))

A = np.array([[0.3, 1.0],
              [0.0, -0.5]])                       # dx/dt = A x + v: eigenvalues +0.3 and -0.5
B = np.array([[1.0, 0.0, 0.7071067811865476],     # v = B u: actuator 3 acts along (1, 1)/sqrt(2)
              [0.0, 1.0, 0.7071067811865476]])
sys_c = control.ss(A, np.eye(2), np.eye(2), 0, states=["p", "w"], outputs=["p", "w"])
plant = Plant.from_control(sys_c, B, -1.0, 1.0, Ts=0.1, name="unstable2x3",
                           actuator_names=["u_p", "u_w", "u_diag"],
                           faults={"none": {}, "stuck": {"stuck": [{"actuator": 3, "position": 0.3}]}},
                           controller={"N": 10, "Q": [1.0, 1.0], "R_v": 1.0, "R_u": 1.0})
print(f"{plant.name}: n={plant.n}, m={plant.m}, Ts={plant.Ts} s, "
      f"eigenvalues of A_d {np.round(np.linalg.eigvals(plant.A), 4).tolist()}")

df = estimate(EstimateConfig(plant=plant, faults=("none", "stuck"), rays="grid:16", tol=1e-3, jobs=1,
                             out=str(OUT / "unstable2x3.parquet")))
figures = write_figures(df, OUT)
print(df.groupby(["fault", "controller"]).r_lo.median().unstack().round(3).to_string())


def ncr_bound(fault_name: str, d: np.ndarray) -> np.ndarray:
    """Return standard MPC's NCR radius along the rays ``d`` (rows), from the unstable mode alone."""
    lam, vecs = np.linalg.eig(plant.A.T)
    i = int(np.argmax(lam.real))
    w, lam = vecs[:, i].real, lam[i].real              # left eigenvector: z = w'x, z+ = lam z + w'B_v v
    fault = plant.fault(fault_name)
    c = (w @ plant.Bv @ plant.B)                       # z+ = lam z + c'u
    lo, hi = fault.lo.copy(), fault.hi.copy()
    for j, pos in fault.stuck:                         # 0-based actuator index, position
        lo[j] = hi[j] = pos
    bmin, bmax = np.minimum(c * lo, c * hi).sum(), np.maximum(c * lo, c * hi).sum()
    wd = d @ w                                         # NCR of z: (-bmax/(lam-1), -bmin/(lam-1))
    return np.where(wd > 0, -bmin / ((lam - 1) * wd), -bmax / ((lam - 1) * wd))


failures = []
if not df.status.isin(["ok"]).all():
    failures.append(f"rays not ok: {df.status.value_counts().to_dict()}")
for fault_name, part in df[df.controller == "standard"].groupby("fault"):
    d = part[[f"d_{i}" for i in range(plant.n)]].to_numpy()
    err = np.max(np.abs(part.r_ncr.to_numpy() / ncr_bound(fault_name, d) - 1))
    print(f"{fault_name}: standard MPC's r_ncr vs the modal bound, max relative difference {err:.1e}")
    if err > 1e-6:
        failures.append(f"{fault_name}: r_ncr differs from the modal bound by {err:.1e}")
if (df.r_lo > df.r_ncr * (1 + 1e-9)).any():
    failures.append("a ray converged beyond its NCR bound")
pair = df.pivot_table(index=["fault", "ray"], columns="controller", values="r_ncr")
if (pair.fca > pair.standard * (1 + 1e-9)).any():
    failures.append("FCA-MPC's NCR bound exceeds standard MPC's on some ray")
# with actuator 3 stuck the two free actuators form a square invertible B_f: the pseudo-inverse meets every
# attainable v, so FCA-MPC's feasible region is the attainable set and both bounds coincide
stuck = pair.loc["stuck"]
if not np.allclose(stuck.fca, stuck.standard, rtol=1e-9, atol=0):
    failures.append("stuck: FCA-MPC's NCR bound differs from standard MPC's although B_f is invertible")
for pth in figures:
    if pth.suffix == ".png":
        print(f"wrote {pth}")
if failures:
    sys.exit("check failed: " + "; ".join(failures))
print("checks passed")
