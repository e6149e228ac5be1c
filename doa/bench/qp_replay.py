"""The QP solvers on the same recorded QPs: doa's exact active-set cache, DAQP hot-started alone, piqp alone.

:func:`record_qps` runs the estimator's bisections on a few rays and records the parameter of every QP the
closed loop asks for, in order (the cache's misses and hits alike); :func:`replay` solves the same sequence
with each method and reports the mean µs per QP (CPU time of this process, so that other programs on a
shared machine move it less than wall time) and the largest error against the exact reference: the dense
KKT solution of the active set DAQP ends on, checked primal and dual feasible (:func:`kkt_reference`).

``python -m doa.bench.qp_replay [plant] [fault] [rays]`` prints the table.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from doa.controllers.base import CondensedMPC
from doa.estimator.bisection import search_ray
from doa.estimator.rays import make_rays
from doa.loop.closedloop import ClosedLoop
from doa.plant.model import load_plant
from doa.qp.backend import make_backend


def record_qps(plant, fault: str, controller: str, rays: str = "sphere:16", tol: float = 1e-4) -> np.ndarray:
    """Return the states (T, n) at which the bisections of ``rays`` solved the controller's QP, in order."""
    loop = ClosedLoop(plant, fault, controller)
    qp = loop.ctl.qp
    seen: list[np.ndarray] = []
    find = qp.find

    def recording(cache, p, x, ref):
        seen.append(np.array(x, dtype=float))
        return find(cache, p, x, ref)

    qp.find = recording
    for d in make_rays(rays, plant.C, 0, (0, 1), None).D:
        search_ray(loop, d, tol)
    return np.array(seen)


def kkt_reference(qp: CondensedMPC, c: np.ndarray, sides: np.ndarray) -> np.ndarray:
    """Solve the KKT system of active set ``sides`` densely (numpy); raise unless it is the optimum."""
    G, lo, hi = qp.constraint_rows()
    up, dn = sides > 0, sides < 0
    GA = np.vstack([G[up], G[dn]])
    nA, nz = GA.shape[0], qp.P.shape[0]
    K = np.block([[qp.P, GA.T], [GA, np.zeros((nA, nA))]])
    sol = np.linalg.solve(K, np.concatenate([-c, hi[up], lo[dn]]))
    z, lam = sol[:nz], sol[nz:]
    g = G @ z
    scale = 1.0 + np.abs(c).max()
    if not (np.all(g <= hi + 1e-9) and np.all(g >= lo - 1e-9) and np.all(lam[: up.sum()] >= -1e-9 * scale)
            and np.all(lam[up.sum():] <= 1e-9 * scale)):
        raise AssertionError("the active set is not the optimum's")
    return z


def _fresh(qp: CondensedMPC, **kw) -> CondensedMPC:
    return CondensedMPC(qp.P, qp.Lx, qp.c0, qp.G, qp.lo, qp.hi, Lw=qp.Lw, **kw)


def replay(plant, fault: str, controller: str, X: np.ndarray) -> list[dict]:
    """Mean µs per QP and the largest error of each method on the states ``X`` (one pass each, in order)."""
    qp = ClosedLoop(plant, fault, controller).ctl.qp
    out = []

    def timed(name, solve, counts=None):
        Z = np.empty((len(X), qp.P.shape[0]))
        t0 = time.process_time()
        for i, x in enumerate(X):
            Z[i] = solve(x)
        us = (time.process_time() - t0) / len(X) * 1e6
        out.append({"method": name, "us_per_qp": round(us, 1), "Z": Z, "counts": counts})
        return Z

    d = make_backend("daqp")
    G = qp.G
    if G is None:
        d.setup(qp.P, qp.c0, box_lo=qp.lo, box_hi=qp.hi)
    else:
        d.setup(qp.P, qp.c0, G=G, lo=qp.lo, hi=qp.hi)

    def daqp_solve(x):
        d.update(c=qp.Lx @ x + qp.c0)  # hot start: the working set of the previous solve
        r = d.solve()
        sides.append(r.box_sides if G is None else r.sides)
        return r.x

    sides: list[np.ndarray] = []
    timed("DAQP hot-started alone", daqp_solve)
    ref = np.array([kkt_reference(qp, qp.Lx @ x + qp.c0, s) for x, s in zip(X, sides, strict=True)])
    for miss in (None, "daqp"):
        for pdas in (True, False):
            if miss is None and not pdas:
                continue
            q = _fresh(qp, miss=miss, pdas=pdas)
            label = f"cache, miss by {miss or 'piqp'}{'' if pdas else ' (no PDAS)'}"
            timed(f"{label}, fresh", lambda x, q=q: q.solve(x)[0], dict(q.solved_by))
            out[-1]["counts"] = dict(q.solved_by)
            timed(f"{label}, warm second pass", lambda x, q=q: q.solve(x)[0])
    p = make_backend("piqp", qp.eps)
    if G is None:
        p.setup(qp.P, qp.c0, box_lo=qp.lo, box_hi=qp.hi)
    else:
        p.setup(qp.P, qp.c0, G=G, lo=qp.lo, hi=qp.hi)

    def piqp_solve(x):
        p.update(c=qp.Lx @ x + qp.c0)
        return p.solve().x

    timed("piqp alone (eps 1e-12)", piqp_solve)
    for r in out:
        r["max_error"] = float(np.abs(r.pop("Z") - ref).max())
    return out


def main(argv=None) -> None:
    """Print the replay table for a plant and fault (default mimo2x5 stuck, sphere:16 rays)."""
    argv = sys.argv[1:] if argv is None else argv
    name, fault, rays = (argv + ["mimo2x5", "stuck", "sphere:16"][len(argv):])[:3]
    plant = load_plant(name)
    for controller in ("fca", "standard"):
        X = record_qps(plant, fault, controller, rays)
        print(f"{name} {fault} {controller}: {len(X)} recorded QPs")
        for r in replay(plant, fault, controller, X):
            print(f"  {r['method']:<48} {r['us_per_qp']:>8} us  max error {r['max_error']:.1e}"
                  f"{'  misses solved by ' + str(r['counts']) if r['counts'] else ''}")


if __name__ == "__main__":
    main()
